"""A measurement file streamed live: `gearmon ingest` -> `gearmon monitor --baseline` raises the
same alarms as `gearmon analyze` on the same file, to the window and the statistic; the sensor API
(services.nodes.sensor.SensorPublisher) publishes what a DAQ hands it correctly; and the README's
plain-zenoh publisher, run as written, is understood by the monitor. Real Zenoh on 127.0.0.1 (a
router in this process), nodes as subprocesses."""

from __future__ import annotations

import json
import re
import time
from pathlib import Path

import numpy as np
import pytest

from schemas import accel_chunk, keys
from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from services.nodes.up import NodeProcess, free_port
from test_analyze import wait_alive
from test_measurements import FS, WINDOW, rig, write_csv

ROOT = Path(__file__).resolve().parents[1]


class Alarms:
    def __init__(self, session, pattern: str):
        self.items: list[dict] = []
        self._sub = session.declare_subscriber(keys.alarm(pattern), lambda s: self.items.append(json.loads(s.payload.to_bytes())))

    def close(self):
        self._sub.undeclare()


def wait_windows(session, gearboxes: dict[str, int], timeout: float = 120.0) -> None:
    """Until the monitor says (gearmon/<gearbox>/state) it has seen every window of each gearbox."""
    deadline = time.monotonic() + timeout
    seen: dict[str, int] = {}
    while any(seen.get(g, -1) < n for g, n in gearboxes.items()):
        assert time.monotonic() < deadline, f"windows {seen} of {gearboxes} within {timeout} s"
        for g in gearboxes:
            for reply in session.get(keys.state(g), timeout=1.0):
                if reply.ok is not None:
                    seen[g] = json.loads(reply.ok.payload.to_bytes())["counters"].get("windows", -1)
        time.sleep(0.1)


def essentials(alarms) -> list[tuple]:
    return sorted((a["gearbox"], a["chart"], a["feature"], a["window_index"], a["transition"], a["direction"],
                   a["statistic"], a["window_start_s"]) for a in alarms)


@pytest.mark.slow
def test_ingest_to_monitor_raises_the_alarms_analyze_finds(tmp_path):
    from diagnostics.monitor import MonitorConfig
    from services.tools.analysis import analyze_file
    from services.settings import FileSource

    healthy = 40 * WINDOW
    x = rig(healthy, 25 * WINDOW, seed=3)
    csv = tmp_path / "bench_rig.csv"
    write_csv(csv, x, ["acc_a", "acc_b"])
    saved = tmp_path / "b.json"
    # The baseline: phase I on the healthy part of channel acc_a, saved as a user would.
    learn = analyze_file(FileSource(file=csv, sample_rate=FS, channel=["acc_a"], end=healthy / FS),
                         MonitorConfig(window=WINDOW, learn_windows=30))
    saved.write_text(next(iter(learn.gearboxes.values())).baseline.model_dump_json())
    from diagnostics.baseline import Baseline

    baseline = Baseline.model_validate_json(saved.read_text())
    start = 10 * WINDOW / FS  # a part of the file, from a whole window in
    offline = analyze_file(FileSource(file=csv, sample_rate=FS, start=start), MonitorConfig(window=WINDOW), baseline)
    expected = [a.model_dump(mode="json") for g in offline.gearboxes.values() for a in g.alarms]
    assert {a["gearbox"] for a in expected if a["transition"] == "raised"} == {"bench_rig.acc_a", "bench_rig.acc_b"}

    router = f"tcp/127.0.0.1:{free_port()}"
    nodes = []
    try:
        with open_session(zenoh_config(mode="router", listen=[router])), \
                open_session(zenoh_config(connect=[router])) as session:
            alarms = Alarms(session, keys.check_gearbox_pattern("bench_rig.*"))
            monitor = NodeProcess("monitor", "--connect", router, "--gearbox", "bench_rig.*", "--baseline", saved,
                                  "--window", WINDOW, "--state-dir", tmp_path / "state")
            nodes.append(monitor)
            wait_alive(session, "monitor")
            ingest = NodeProcess("ingest", csv, "--sample-rate", FS, "--start", start, "--speed", "max",
                                 "--connect", router)
            nodes.append(ingest)
            assert ingest.wait(120) == 0
            windows = {g.gearbox: g.windows for g in offline.gearboxes.values()}
            wait_windows(session, {g: n - 1 for g, n in windows.items()})
            time.sleep(0.3)  # alarms are published before the state that counts their window
            live = list(alarms.items)
            alarms.close()
    finally:
        for node in reversed(nodes):
            if node.alive():
                node.stop(15)
    assert essentials(live) == essentials(expected)


def test_sensor_publisher_publishes_what_a_daq_hands_it(tmp_path):
    from schemas.messages import NodeStatus, Source, Tach
    from services.nodes.sensor import SensorPublisher

    router = f"tcp/127.0.0.1:{free_port()}"
    got: dict[str, list] = {"accel": [], "tach": [], "status": []}
    with open_session(zenoh_config(mode="router", listen=[router])), \
            open_session(zenoh_config(connect=[router])) as listener, \
            open_session(zenoh_config(connect=[router])) as daq:
        subs = [listener.declare_subscriber(f"gearmon/press-7/{k}", lambda s, k=k: got[k].append(s.payload.to_bytes()))
                for k in got]
        with SensorPublisher(daq, "press-7", sample_rate=25600.0, units="g", chunk=1000,
                             description={"sensor": "PCB 352C33"}) as sensor:
            wait_alive(listener, "sensor")
            blocks = [np.arange(n, dtype=np.float64) + 0.5 for n in (2500, 10, 1000)]
            firsts = [sensor.write(blocks[0], tach=[100, 2100]), sensor.write(blocks[1]), sensor.write(blocks[2], tach=[])]
            reply = next(iter(listener.get(keys.source("press-7"), timeout=5.0)))
            source = Source.model_validate_json(reply.ok.payload.to_bytes())
            with pytest.raises(ValueError, match="1-D array"):
                sensor.write(np.zeros((3, 2)))
            with pytest.raises(ValueError, match="tach pulses must lie"):
                sensor.write(np.zeros(5), tach=[1])
        deadline = time.monotonic() + 10
        while len(got["accel"]) < 5 or not got["status"] or NodeStatus.model_validate_json(got["status"][-1]).state != "stopped":
            assert time.monotonic() < deadline, {k: len(v) for k, v in got.items()}
            time.sleep(0.05)
        for s in subs:
            s.undeclare()
    assert firsts == [0, 2500, 2510]
    chunks = [accel_chunk.decode(p) for p in got["accel"]]
    assert [(c.first_index, c.samples.size) for c in chunks] == [(0, 1000), (1000, 1000), (2000, 500), (2500, 10), (2510, 1000)]
    assert all(c.sample_rate == 25600.0 and c.units == "g" for c in chunks)
    assert chunks[3].sensor_time_s == pytest.approx(2500 / 25600.0)
    np.testing.assert_array_equal(np.concatenate([c.samples for c in chunks]), np.concatenate(blocks).astype(np.float32))
    tach = [Tach.model_validate_json(p) for p in got["tach"]]
    # Pulses go with the chunk they fall in; the block without a tach sends none; an empty one says so.
    assert [(t.block_start_index, t.pulse_indices) for t in tach] == [(0, [100]), (1000, []), (2000, [2100]), (2510, [])]
    states = [NodeStatus.model_validate_json(p) for p in got["status"]]
    assert states[0].state == "starting" and states[-1].state == "stopped" and states[-1].role == "sensor"
    assert states[-1].counters["samples"] == 3510 and states[-1].last_index == 3509
    assert source.role == "sensor" and source.units == "g" and source.description == {"sensor": "PCB 352C33"}


def readme_snippet(title: str) -> str:
    text = (ROOT / "README.md").read_text()
    m = re.search(rf"<!-- {title} -->\s*```python\n(.*?)```", text, re.S)
    assert m, f"README.md has no python block after <!-- {title} -->"
    return m.group(1)


@pytest.mark.parametrize("title", ["sensor-api", "plain-zenoh"])
def test_the_readme_publishers_as_written_are_monitored(tmp_path, title):
    """Each README example, with its endpoint pointed at a test router and a DAQ of noise, publishes
    a stream a monitor learns its baseline from and charts, with no rejected chunk."""
    router = f"tcp/127.0.0.1:{free_port()}"
    code = readme_snippet(title).replace("tcp/127.0.0.1:7447", router)
    nodes = []
    try:
        with open_session(zenoh_config(mode="router", listen=[router])), \
                open_session(zenoh_config(connect=[router])) as session:
            monitor = NodeProcess("monitor", "--connect", router, "--gearbox", "press-7", "--learn", 5,
                                  "--window", 1000, "--state-dir", tmp_path / "state")
            nodes.append(monitor)
            wait_alive(session, "monitor")
            rng = np.random.default_rng(0)

            def read_daq(n: int) -> np.ndarray:  # the snippets' stand-in for the acquisition
                return rng.normal(size=n)

            exec(compile(code, f"README.md:{title}", "exec"), {"read_daq": read_daq, "__name__": "readme"})
            deadline = time.monotonic() + 30
            state = None
            while state is None or state["counters"].get("windows", 0) < 20:
                assert time.monotonic() < deadline, state
                for reply in session.get(keys.state("press-7"), timeout=1.0):
                    if reply.ok is not None:
                        state = json.loads(reply.ok.payload.to_bytes())
                time.sleep(0.1)
    finally:
        for node in nodes:
            node.stop(15)
    assert state["phase"] == "monitoring" and state["counters"]["rejected"] == 0 and state["counters"]["gaps"] == 0


@pytest.mark.slow
def test_up_with_a_file_in_place_of_the_simulator_prints_the_alarms_analyze_finds(tmp_path):
    import subprocess
    import sys

    x = rig(40 * WINDOW, 20 * WINDOW, seed=5)[:, :1]
    csv = tmp_path / "shop.csv"
    write_csv(csv, x, ["acc"])
    common = ["--sample-rate", FS, "--window", WINDOW, "--learn", 30]
    r = subprocess.run([sys.executable, "-m", "services.cli", "analyze", csv, *map(str, common), "--json"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    expected = [json.loads(line) for line in r.stdout.splitlines()]
    assert any(a["transition"] == "raised" and a["window_start_s"] >= 40 * WINDOW / FS for a in expected)
    out = tmp_path / "up"
    r = subprocess.run([sys.executable, "-m", "services.cli", "up", "--file", csv, *map(str, common), "--speed", "max",
                        "--no-view", "--no-record", "--listen", f"tcp/127.0.0.1:{free_port()}", "--out", out,
                        "--duration", "120"], capture_output=True, text=True, cwd=ROOT, timeout=180)
    assert r.returncode == 0, r.stderr
    assert "published to its end" in r.stderr
    live = [json.loads(line) for line in (out / "alarms.jsonl").read_text().splitlines()]
    assert essentials(live) == essentials(expected)


def test_ingest_answers_what_it_publishes_and_says_when_it_stops(tmp_path):
    from schemas.messages import NodeStatus, Source

    x = rig(10 * WINDOW, 0)  # 0.2 s at 20 kHz, published in real time
    csv = tmp_path / "cell4.csv"
    write_csv(csv, x, ["acc_a", "acc_b"])
    router = f"tcp/127.0.0.1:{free_port()}"
    statuses: list[bytes] = []
    with open_session(zenoh_config(mode="router", listen=[router])), \
            open_session(zenoh_config(connect=[router])) as session:
        sub = session.declare_subscriber("gearmon/cell4.acc_b/status", lambda s: statuses.append(s.payload.to_bytes()))
        ingest = NodeProcess("ingest", csv, "--sample-rate", FS, "--channel", "acc_b", "--channel", "acc_a",
                             "--start", 0.05, "--end", 0.2, "--speed", 0.25, "--teeth", 23, "--shaft-hz", 24.5, "--connect", router)
        try:
            wait_alive(session, "ingest")
            reply = next(r for r in session.get(keys.source("cell4.acc_b"), timeout=5.0) if r.ok is not None)
            source = Source.model_validate_json(reply.ok.payload.to_bytes())
            assert ingest.wait(60) == 0
            deadline = time.monotonic() + 10
            while not statuses or NodeStatus.model_validate_json(statuses[-1]).state != "stopped":
                assert time.monotonic() < deadline, statuses
                time.sleep(0.05)
        finally:
            if ingest.alive():
                ingest.stop(10)
        sub.undeclare()
    assert source.role == "ingest" and source.file == str(csv.resolve()) and source.channel == "acc_b"
    assert source.sample_rate == FS and source.chunk == 200 and source.first_index == 1000 and source.speed == 0.25
    assert source.duration_s == pytest.approx((10 * WINDOW - 1000) / FS)  # a CSV's length is known from --end
    assert source.description["teeth"] == 23 and source.description["shaft_hz"] == 24.5
    last = NodeStatus.model_validate_json(statuses[-1])
    assert last.role == "ingest" and last.counters["samples"] == 10 * WINDOW - 1000 and last.last_index == 10 * WINDOW - 1
