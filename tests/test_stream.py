"""The streaming service end to end, on real Zenoh over 127.0.0.1: an in-process router, nodes as
subprocesses (`python -m services.cli ...`) stopped with SIGINT, and a subscriber that decodes every
message with the JSON Schema files (and schemas/accel_chunk.md) alone."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import zenoh

from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from services.nodes.up import NodeProcess, free_port, wait_for_port

ROOT = Path(__file__).resolve().parents[1]
SCHEMAS = {p.name.split(".")[0]: json.loads(p.read_text()) for p in (ROOT / "schemas" / "json").glob("*.schema.json")}
VALIDATORS = {name: jsonschema.Draft202012Validator(s) for name, s in SCHEMAS.items()}
# Which schema each key's last chunks call for; only what the schema files themselves say.
TOPIC_SCHEMA = {"tach": "tach", "feature": "feature_sample", "chart": "chart_point", "alarm": "alarm",
                "status": "node_status"}
HEADER = np.dtype([(name, fmt) for name, fmt, _ in SCHEMAS["accel_chunk"]["x-gearmon-encoding"]["header"]])
FS = 30800.0
WINDOW = 2800


def decode_accel(payload: bytes) -> dict:
    """The accel chunk decoded from its documented layout with numpy, then checked against its schema."""
    h = np.frombuffer(payload, HEADER, count=1)[0]
    samples = np.frombuffer(payload, "<f4", count=int(h["n_samples"]), offset=int(h["header_size"]))
    doc = {"schema_version": int(h["schema_version"]), "first_index": int(h["first_index"]),
           "sample_rate": float(h["sample_rate"]), "sensor_time_s": float(h["sensor_time_s"]),
           "units": h["units"].decode(), "samples": samples}
    # Validating thousands of float lists would make this subscriber the bottleneck: the schema is
    # checked on the header and the first samples; every sample was decoded above.
    VALIDATORS["accel_chunk"].validate(dict(doc, samples=samples[:8].tolist()))
    return doc


class Collector:
    """Subscribes to gearmon/** and keeps every message, validated against its schema file."""

    def __init__(self, endpoint: str, pattern: str = "gearmon/**", delay: float = 0.0):
        self._delay = delay
        self.messages: list[tuple[str, str, dict]] = []  # (gearbox, topic, document)
        self.arrivals: list[float] = []  # time.monotonic() at reception, one per message
        self.wall_arrivals: list[float] = []  # time.time() at reception, one per message
        self.errors: list[str] = []
        self._session = zenoh.open(zenoh_config(connect=[endpoint]))
        self._sub = self._session.declare_subscriber(pattern, self._on_sample)

    def _on_sample(self, sample) -> None:
        if self._delay:
            time.sleep(self._delay)  # a slow consumer
        parts = str(sample.key_expr).split("/")
        gearbox, topic = parts[1], parts[2]
        try:
            if topic == "accel":
                doc = decode_accel(sample.payload.to_bytes())
            else:
                doc = json.loads(sample.payload.to_bytes())
                VALIDATORS[TOPIC_SCHEMA[topic]].validate(doc)
            self.arrivals.append(time.monotonic())
            self.wall_arrivals.append(time.time())
            self.messages.append((gearbox, topic, doc))
        except Exception as exc:  # noqa: BLE001 - every failure is reported by the test
            self.errors.append(f"{sample.key_expr}: {exc}")

    def of(self, topic: str, gearbox: str | None = None) -> list[dict]:
        return [d for g, t, d in list(self.messages) if t == topic and (gearbox is None or g == gearbox)]

    def wait_for(self, predicate, timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate(self):
                return True
            time.sleep(0.05)
        return False

    def close(self) -> None:
        self._sub.undeclare()
        self._session.close()


@pytest.fixture
def router():
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    node = NodeProcess("router", "--listen", endpoint)
    wait_for_port("127.0.0.1", port, process=node)
    yield endpoint
    assert node.stop() == 0


@pytest.fixture
def collector(router):
    c = Collector(router)
    yield c
    c.close()


def run_sim(endpoint: str, gearbox: str, *args: str, timeout: float = 60.0) -> int:
    sim = NodeProcess("sim", "--gearbox", gearbox, "--connect", endpoint, *args)
    return sim.wait(timeout)


def test_simulator_publishes_every_sample_once_in_order(router, collector):
    assert run_sim(router, "gb1", "--speed", "max", "--duration", "1", "--chunk", "500") == 0
    assert collector.wait_for(lambda c: any(d["state"] == "stopped" for d in c.of("status")), 10)
    chunks = collector.of("accel", "gb1")
    assert [c["first_index"] for c in chunks] == list(range(0, 30800, 500))
    assert sum(len(c["samples"]) for c in chunks) == 30800
    assert all(c["sample_rate"] == FS and c["units"] == "m/s^2" for c in chunks)
    assert all(abs(c["sensor_time_s"] - c["first_index"] / FS) < 1e-12 for c in chunks)
    tach = collector.of("tach", "gb1")
    pulses = [p for t in tach for p in t["pulse_indices"]]
    assert pulses == sorted(pulses) and len(pulses) in (21, 22, 23)  # 22 Hz pinion for 1 s
    assert np.allclose(np.diff(pulses), 1400, atol=1)
    assert not collector.errors


def test_a_closing_session_delivers_what_it_queued_behind_a_slow_subscriber(router):
    # Closing a zenoh session drops what waits in its transmission queue; open_session drains first
    # (a query round trip to the router), so a node that exits loses nothing of what it published.
    got = []

    def slow(sample):
        got.append(int.from_bytes(sample.payload.to_bytes()[:4], "little"))
        time.sleep(0.0002)

    with open_session(zenoh_config(connect=[router])) as sub_session:
        sub = sub_session.declare_subscriber("gearmon/gb1/accel", slow)
        with open_session(zenoh_config(connect=[router])) as pub_session:
            pub = pub_session.declare_publisher("gearmon/gb1/accel", congestion_control=zenoh.CongestionControl.BLOCK)
            deadline = time.monotonic() + 15  # until the router has routed the subscriber to the publisher
            while not pub.matching_status.matching:
                assert time.monotonic() < deadline, "the publisher never matched the subscriber"
                time.sleep(0.02)
            for i in range(5000):
                pub.put(i.to_bytes(4, "little") + bytes(1276))
        deadline = time.monotonic() + 60
        while len(got) < 5000 and time.monotonic() < deadline:
            time.sleep(0.05)
        sub.undeclare()
    assert got == list(range(5000))


def test_simulator_never_publishes_ahead_of_its_schedule(router, collector):
    speed = 4.0
    assert run_sim(router, "gb1", "--speed", f"{speed:g}", "--duration", "3") == 0
    assert collector.wait_for(lambda c: sum(len(d["samples"]) for d in c.of("accel")) == 92400, 20)
    accel = [(t, d) for t, (g, topic, d) in zip(collector.wall_arrivals, collector.messages) if topic == "accel"]
    assert sum(len(d["samples"]) for _, d in accel) == 92400
    # The sim's schedule starts after its "starting" status, stamped with its wall clock: chunk k may
    # leave only once the sensor time of its last sample, divided by the speed, has elapsed since
    # then. Never early; a loaded machine may make any chunk late (the first one included), and the
    # sim then catches up, which this check does not confuse with being early.
    started = next(d["wall_time_s"] for d in collector.of("status", "gb1") if d["state"] == "starting")
    schedule = np.array([(d["first_index"] + len(d["samples"])) / FS / speed for _, d in accel])
    arrived = np.array([t for t, _ in accel]) - started
    assert np.all(arrived >= schedule - 0.001), float(np.min(arrived - schedule))


class ManualClock:
    """A clock the test advances: sleeping moves it, and so does the work between chunks."""

    def __init__(self):
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_pacer_schedules_by_absolute_deadlines_so_overheads_do_not_accumulate():
    from services.nodes.sensor import Pacer

    clock = ManualClock()
    pacer = Pacer(speed=2.0, clock=clock)

    class Sleeper(threading.Event):
        def wait(self, timeout=None):
            clock.now += timeout  # the pacer's sleep
            return False

    stop = Sleeper()
    for k in range(1, 1001):
        clock.now += 0.0013  # generating and publishing a chunk takes 1.3 ms
        pacer.wait_until(k * 0.01, stop)  # 10 ms chunks at 2x: one every 5 ms
    assert clock.now - 100.0 == pytest.approx(1000 * 0.005, abs=1e-9)  # no drift: 5.000 s, not 6.3 s
    assert pacer.late == 0
    clock.now += 1.0  # a stall of 1 s: the next chunks go out at once to catch up, and are counted late
    pacer.wait_until(1001 * 0.01, stop)
    assert pacer.late == 1


def start_monitor(endpoint: str, *args: str) -> NodeProcess:
    node = NodeProcess("monitor", "--connect", endpoint, *args)
    return node


def wait_monitor_ready(collector: Collector, endpoint: str, timeout: float = 20.0) -> None:
    """Until a monitor's liveliness token is visible through the router."""
    deadline = time.monotonic() + timeout
    with open_session(zenoh_config(connect=[endpoint])) as session:
        while time.monotonic() < deadline:
            if list(session.liveliness().get("gearmon/node/monitor/*", timeout=1.0)):
                return
            time.sleep(0.1)
    raise AssertionError("no monitor became alive")


ONSET_S = 4.0
ONSET_WINDOW = round(ONSET_S * FS) // WINDOW  # 44: the first window after the onset


def test_healthy_then_crack_alarms_after_onset_only_whatever_the_chunking_and_speed(router, collector, tmp_path):
    monitor = start_monitor(router, "--state-dir", tmp_path / "state")
    wait_monitor_ready(collector, router)
    # Three gearboxes with the same seed and crack, each chunked and paced differently, at once.
    runs = {"gb-a": ["--chunk", "308", "--speed", "max"], "gb-b": ["--chunk", "1000", "--speed", "10"],
            "gb-c": ["--chunk", "97", "--speed", "max"]}
    sims = [NodeProcess("sim", "--gearbox", g, "--connect", router, "--crack", "0.1", "--onset", f"{ONSET_S:g}",
                        "--duration", "6", *a) for g, a in runs.items()]
    assert [s.wait(60) for s in sims] == [0, 0, 0]
    windows = round(6 * FS) // WINDOW  # 66
    assert collector.wait_for(lambda c: all(len(c.of("feature", g)) == windows for g in runs), 20), \
        {g: len(collector.of("feature", g)) for g in runs}
    assert monitor.stop() == 0
    assert not collector.errors, collector.errors[:3]

    def summary(gearbox):
        return [(a["chart"], a["window_index"], a["transition"], a["direction"], a["statistic"])
                for a in collector.of("alarm", gearbox)]

    alarms = summary("gb-a")
    assert summary("gb-b") == alarms and summary("gb-c") == alarms
    raised = [a for a in collector.of("alarm", "gb-a") if a["transition"] == "raised"]
    assert raised, "a 10 % crack must raise an alarm"
    assert all(a["window_start_s"] >= ONSET_S for a in collector.of("alarm", "gb-a")), "alarm before the onset"
    first = min(a["window_index"] for a in raised)
    assert ONSET_WINDOW <= first <= ONSET_WINDOW + 5, f"first alarm at window {first}"
    for a in raised:
        assert a["window_start_s"] == pytest.approx(a["window_index"] * WINDOW / FS)
        assert a["window_end_s"] == pytest.approx((a["window_index"] + 1) * WINDOW / FS)
        assert a["direction"] == "above" and a["severity"] == "alarm" and a["statistic"] > a["ucl"]
    # Phase I on the first 30 windows, then charts on every later window.
    features = collector.of("feature", "gb-a")
    assert [f["phase"] for f in features] == ["learning"] * 30 + ["monitoring"] * (windows - 30)
    assert len(collector.of("chart", "gb-a")) == 3 * (windows - 30)  # shewhart, ewma, cusum
    final = [s for s in collector.of("status", "gb-a") if s["role"] == "monitor"][-1]
    assert final["counters"]["windows"] == windows and final["counters"]["gaps"] == 0
    assert final["counters"]["rejected"] == 0 and not final["sensor_fault"]
    saved = json.loads((tmp_path / "state" / "gb-a.baseline.json").read_text())
    VALIDATORS["baseline"].validate(saved)
    assert saved["features"]["std"]["n"] == 30


def test_state_query_bad_data_and_resume_from_saved_state(router, collector, tmp_path):
    state = tmp_path / "state"
    monitor = start_monitor(router, "--state-dir", state, "--learn", "10")
    wait_monitor_ready(collector, router)
    assert run_sim(router, "gb1", "--speed", "max", "--duration", "1.5") == 0
    assert collector.wait_for(lambda c: len(c.of("feature", "gb1")) == 16, 20)
    with open_session(zenoh_config(connect=[router])) as session:
        # Bad data on the real key: garbage, a wrong schema version, NaN samples. The node goes on.
        from schemas import accel_chunk

        pub = session.declare_publisher("gearmon/gb1/accel")
        good = accel_chunk.encode(46200, FS, 1.5, np.zeros(308))
        for payload in (b"garbage", good[:4] + b"\x09\x00" + good[6:],
                        accel_chunk.encode(46200, FS, 1.5, np.full(308, np.nan))):
            pub.put(payload)
        assert collector.wait_for(
            lambda c: any(s["sensor_fault"] and s["counters"]["rejected"] >= 3 for s in c.of("status", "gb1")), 10)
        # The schema-only subscriber refuses the garbage and the unknown version too (NaN is a number to it).
        assert len(collector.errors) == 2
        collector.errors.clear()
        replies = [r.ok for r in session.get("gearmon/*/state", timeout=5.0) if r.ok is not None]
    assert len(replies) == 1 and str(replies[0].key_expr) == "gearmon/gb1/state"
    doc = json.loads(replies[0].payload.to_bytes())
    VALIDATORS["monitor_state"].validate(doc)
    assert doc["phase"] == "monitoring" and doc["baseline"]["features"]["std"]["n"] == 10
    assert doc["counters"]["rejected"] == 3 and doc["counters"]["windows"] == 16
    assert monitor.stop() == 0
    saved_baseline = (state / "gb1.baseline.json").read_text()

    # Restart: the new monitor resumes in phase II with the same baseline; a restarted sensor
    # (index 0 again) is a reported restart, not a crash. A full window of good data clears the fault.
    collector.messages.clear()
    monitor = start_monitor(router, "--state-dir", state, "--learn", "10")
    wait_monitor_ready(collector, router)
    assert run_sim(router, "gb1", "--speed", "max", "--duration", "0.5") == 0
    assert collector.wait_for(lambda c: len(c.of("feature", "gb1")) == 5, 20)
    assert {f["phase"] for f in collector.of("feature", "gb1")} == {"monitoring"}
    assert collector.wait_for(lambda c: any(s["role"] == "monitor" and not s["sensor_fault"]
                                            and s["counters"]["restarts"] == 1 for s in c.of("status", "gb1")), 10)
    assert monitor.stop() == 0
    assert (state / "gb1.baseline.json").read_text() == saved_baseline
    assert not collector.errors, collector.errors[:3]


def test_given_baseline_skips_phase_one(router, collector, tmp_path):
    from diagnostics.baseline import Baseline

    path = tmp_path / "baseline.json"
    path.write_text(Baseline.given(mu0=0.0784, sigma=0.0005).model_dump_json())
    monitor = start_monitor(router, "--baseline", path, "--state-dir", tmp_path / "state", "--charts", "ewma")
    wait_monitor_ready(collector, router)
    assert run_sim(router, "gb1", "--speed", "max", "--duration", "0.5") == 0
    assert collector.wait_for(lambda c: len(c.of("chart", "gb1")) == 5, 20)
    assert monitor.stop() == 0
    assert {f["phase"] for f in collector.of("feature", "gb1")} == {"monitoring"}
    assert {c["chart"] for c in collector.of("chart", "gb1")} == {"ewma"}
    assert all(c["cl"] == 0.0784 for c in collector.of("chart", "gb1"))


def test_the_plain_zenoh_alarm_subscriber_of_the_docs_works_as_printed(router):
    import re
    import signal
    import subprocess
    import sys

    text = (ROOT / "docs" / "streaming.md").read_text()
    code = re.search(r"<!-- plain-zenoh-alarms.*?-->\n```python\n(.*?)```", text, re.S).group(1)
    code = code.replace("tcp/127.0.0.1:7447", router)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    from schemas.messages import Alarm

    alarm = Alarm(gearbox="gb9", chart="ewma", feature="std", window_index=110, window_start_s=10.0,
                  window_end_s=10.0909, statistic=0.0796, cl=0.0784, ucl=0.0789, lcl=0.0779,
                  direction="above", transition="raised", severity="alarm")
    try:
        with open_session(zenoh_config(connect=[router])) as session:
            line = ""
            deadline = time.monotonic() + 20
            while not line and time.monotonic() < deadline:
                session.put("gearmon/gb9/alarm", alarm.model_dump_json())  # until its subscriber is up
                time.sleep(0.3)
                import select

                if select.select([proc.stdout], [], [], 0.2)[0]:
                    line = proc.stdout.readline()
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=10)
    assert line.split() == ["gb9", "raised", "ewma", "std", "window", "110", "at", "10.00", "s"]


def test_a_monitor_whose_token_is_visible_already_subscribes_and_answers(router, tmp_path):
    # The token is the readiness signal: the moment it is seen, a publisher on the accel key and a
    # querier on the state key must find the monitor's subscriber and queryable.
    monitor = start_monitor(router, "--gearbox", "gb1", "--state-dir", tmp_path / "state")
    seen = threading.Event()
    matched: list[tuple[bool, bool]] = []
    with open_session(zenoh_config(connect=[router])) as session:
        accel = session.declare_publisher("gearmon/gb1/accel")
        state = session.declare_querier("gearmon/gb1/state")

        def on_token(sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT and not seen.is_set():
                matched.append((accel.matching_status.matching, state.matching_status.matching))
                seen.set()

        session.liveliness().declare_subscriber("gearmon/node/monitor/*", on_token)
        assert seen.wait(30), "no monitor became alive"
        accel.undeclare()
        state.undeclare()
    assert monitor.stop() == 0
    assert matched == [(True, True)]
