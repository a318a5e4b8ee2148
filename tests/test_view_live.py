"""The viewer headless on a simulated stream, end to end: real Zenoh router, simulator, monitor,
recorder and `gearmon view --save` as subprocesses, stopped with SIGINT; the .rrd read back with
Rerun's own reader. Then the recorded MCAP through `gearmon view FILE.mcap --save`."""

import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from diagnostics.baseline import Baseline
from schemas import accel_chunk
from services.logs import unstamped
from services.recording.reader import RecordingReader
from services.viewer.entities import GearboxPaths
from services.nodes.up import NodeProcess, free_port, wait_for_port
from rrd import recorded_rows
from test_reliability_harness import Traffic, client_config, wait_for

ONSET = 3.0  # s of sensor time: 33 windows, the first LEARN of them phase I
LEARN = 20
DURATION = 7.0
GEARMON = str(Path(sys.executable).parent / "gearmon")
P = GearboxPaths("gb1")


def _rows(rows, entity):
    return [r for r in rows.get(entity, []) if "sensor_time" in r]


def _wait_until_subscribed(session, nodes, timeout=60.0, roles=("monitor", "record", "view")):
    """Until the monitor, the recorder and the view show their liveliness tokens (each declares it
    once subscribed), so that all three see the stream from its first sample."""
    deadline = time.monotonic() + timeout
    for role in roles:
        while not list(session.liveliness().get(f"gearmon/node/{role}/*", timeout=1.0)):
            dead = [n.command for n in nodes if not n.alive()]
            assert not dead and time.monotonic() < deadline, f"not alive: {role} (exited: {dead})"
            time.sleep(0.1)


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("live")
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    connect = ["--connect", endpoint]
    logs = open(tmp / "nodes.log", "wb")
    nodes = []
    observer = None
    try:
        router = NodeProcess("router", "--listen", endpoint, stdout=logs, stderr=logs)
        nodes.append(router)
        wait_for_port("127.0.0.1", port, process=router)
        observer = zenoh.open(client_config(port))
        traffic = Traffic(observer)  # counts from before the first sample
        monitor = NodeProcess("monitor", "--gearbox", "gb1", "--learn", LEARN, "--state-dir", tmp / "state",
                              *connect, stdout=logs, stderr=logs)
        record = NodeProcess("record", "--out", tmp / "run.mcap", *connect, stdout=logs, stderr=logs)
        view = NodeProcess("view", "--save", tmp / "live.rrd", *connect,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        nodes += [monitor, record, view]
        _wait_until_subscribed(observer, (monitor, record, view))
        sim = NodeProcess("sim", "--gearbox", "gb1", "--crack", 0.10, "--onset", ONSET, "--speed", 4,
                          "--duration", DURATION, *connect, stdout=logs, stderr=logs)
        nodes.append(sim)
        assert sim.wait(timeout=120) == 0
        # The last windows through the monitor, then everything it and the simulator published
        # received by the recorder and the viewer (their statuses count it).
        total = round(DURATION * 30800)
        assert wait_for(lambda: (s := traffic.last("monitor", "gb1")) is not None and s.last_index == total - 1
                        and s.counters["windows"] == total // 2800, 60), traffic.last("monitor", "gb1")
        assert traffic.recorder_has_all(), traffic.last("record")
        assert traffic.viewer_has_all("gb1"), traffic.last("view", "gb1")
        codes = {n.command: n.stop() for n in (monitor, record, view)}
        view_err = view.proc.stderr.read().decode()
    finally:
        for node in reversed(nodes):
            node.stop()
        if observer is not None:
            observer.close()
        logs.close()
    return tmp, codes, view_err


def test_view_stops_cleanly_on_sigint_and_says_what_it_logged(live_run):
    _, codes, err = live_run
    assert codes["view"] == 0, err
    assert "gearmon view: logged" in err and "gearboxes gb1" in err and "rejected 0" in err


def test_live_rrd_chart_limits_equal_the_baseline(live_run):
    tmp, *_ = live_run
    baseline = Baseline.model_validate_json((tmp / "state" / "gb1.baseline.json").read_text())
    assert baseline.n == LEARN
    rows = recorded_rows(tmp / "live.rrd")
    mu0, sigma = baseline.mu0, baseline.sigma
    shewhart_ucl = [r["Scalars:scalars"] for r in _rows(rows, P.chart_line("shewhart", "ucl"))]
    assert len(shewhart_ucl) > 20
    assert all(math.isclose(u, mu0 + 3.0 * sigma, rel_tol=1e-12) for u in shewhart_ucl)
    assert all(math.isclose(r["Scalars:scalars"], mu0, rel_tol=1e-12)
               for r in _rows(rows, P.chart_line("shewhart", "cl")))
    # EWMA with exact limits (lambda 0.2, L 3): mu0 + L sigma sqrt(lam/(2-lam) (1-(1-lam)^(2i))).
    ucl = np.array([r["Scalars:scalars"] for r in _rows(rows, P.chart_line("ewma", "ucl"))])
    i = np.arange(1, ucl.size + 1)
    lam = 0.2
    expected = mu0 + 3.0 * sigma * np.sqrt(lam / (2 - lam) * (1 - (1 - lam) ** (2 * i)))
    np.testing.assert_allclose(ucl, expected, rtol=1e-12)
    # The baseline itself is in the file, as the monitor answered the state query.
    (doc,) = rows[P.baseline]
    assert f"| std | {LEARN} | {mu0:.6g} | {sigma:.6g} |" in doc["TextDocument:text"]


def test_live_rrd_has_an_alarm_row_after_onset_and_marked_points(live_run):
    tmp, *_ = live_run
    rows = recorded_rows(tmp / "live.rrd")
    raised = [r for r in _rows(rows, P.alarms) if r["TextLog:text"].startswith("RAISED")]
    assert raised and any(r["sensor_time"] > ONSET for r in raised)
    assert raised[0]["TextLog:level"] == "ERROR"
    # Marked exactly where the statistic is beyond its limits (a false alarm before onset included).
    series = {line: {r["window"]: r["Scalars:scalars"] for r in _rows(rows, P.chart_line("ewma", line))}
              for line in ("statistic", "ucl", "lcl", "out_of_control")}
    beyond = {w for w, z in series["statistic"].items() if not series["lcl"][w] <= z <= series["ucl"][w]}
    assert set(series["out_of_control"]) == beyond
    assert all(series["out_of_control"][w] == series["statistic"][w] for w in beyond)
    assert any(w * 2800 / 30800 > ONSET for w in beyond)
    conditions = [r["TextDocument:text"] for r in _rows(rows, P.condition)]
    assert conditions[0].startswith("### gb1: learning the baseline (phase I)")
    assert any(c.startswith("### gb1: ALARM") for c in conditions)


def test_live_rrd_trace_range_is_the_recorded_range(live_run):
    tmp, *_ = live_run
    rows = recorded_rows(tmp / "live.rrd")
    dropped = _rows(rows, "/view/dropped/raw")[-1]["Scalars:scalars"]
    high = max(r["Scalars:scalars"] for r in _rows(rows, P.accel_max))
    low = min(r["Scalars:scalars"] for r in _rows(rows, P.accel_min))
    samples = np.concatenate([
        accel_chunk.decode(m.data).samples for m in RecordingReader(str(tmp / "run.mcap")).messages()
        if m.topic.endswith("/accel")
    ])
    assert samples.size == round(DURATION * 30800)
    if dropped == 0:
        assert (low, high) == (float(samples.min()), float(samples.max()))
    else:  # the viewer dropped raw chunks for itself: what it shows is still within the true range
        assert samples.min() <= low and high <= samples.max()
    assert len(_rows(rows, P.spectrum_harmonics)) >= DURATION / 0.5 - 2


def test_offline_mcap_view_shows_the_same_charts_and_alarms(live_run):
    tmp, *_ = live_run
    proc = subprocess.run([GEARMON, "view", str(tmp / "run.mcap"), "--save", str(tmp / "offline.rrd")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    live, offline = recorded_rows(tmp / "live.rrd"), recorded_rows(tmp / "offline.rrd")
    for entity in (P.chart_line("ewma", "ucl"), P.chart_line("ewma", "statistic"), P.alarms, P.feature("std")):
        strip = lambda rows: [{k: v for k, v in r.items()} for r in _rows(rows, entity)]  # noqa: E731
        assert strip(offline) == strip(live), entity


def _listening(port: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp) of the sockets listening on ``port``."""
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            local, _, state = line.split()[1:4]
            address, _, hex_port = local.rpartition(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                found.append(address)
    return found


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads the Linux socket table")
def test_serve_web_binds_loopback_only_and_stops_with_the_view(tmp_path):
    router_port, web_port, grpc_port = free_port(), free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{router_port}"
    router = NodeProcess("router", "--listen", endpoint, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    view = None
    try:
        wait_for_port("127.0.0.1", router_port, process=router)
        view = NodeProcess("view", "--serve-web", "--web-port", web_port, "--grpc-port", grpc_port,
                           "--connect", endpoint, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        wait_for_port("127.0.0.1", web_port, timeout=30, process=view)
        with zenoh.open(client_config(router_port)) as session:  # running, not still opening its session
            _wait_until_subscribed(session, (router, view), roles=("view",))
        loopback = "0100007F"  # 127.0.0.1, little-endian hex
        assert _listening(web_port) == [loopback]
        assert _listening(grpc_port) == [loopback]
        assert view.stop() == 0
        assert "web viewer http://127.0.0.1:" in view.proc.stderr.read().decode()
        assert _listening(web_port) == [] and _listening(grpc_port) == []
    finally:
        if view is not None:
            view.stop()
        router.stop()


# The proxy stops on SIGINT without writing the .rrd footer; Rerun's reader says so and reads on.
@pytest.mark.filterwarnings("ignore:RRD file has no footer")
def test_connect_with_a_rerun_url_streams_to_that_viewer(tmp_path):
    from services.viewer.sinks import rerun_executable

    router_port, viewer_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{router_port}"
    # A viewer-less Rerun proxy that saves what reaches it: stands in for a person's viewer.
    proxy = subprocess.Popen([rerun_executable(), "--bind", "127.0.0.1", "--port", str(viewer_port),
                              "--save", str(tmp_path / "received.rrd")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    router = NodeProcess("router", "--listen", endpoint, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_for_port("127.0.0.1", router_port, process=router)
        wait_for_port("127.0.0.1", viewer_port)
        proc = subprocess.run(
            [GEARMON, "view", "--connect", f"rerun+http://127.0.0.1:{viewer_port}/proxy", "--connect", endpoint,
             "--duration", "2"], capture_output=True, text=True, timeout=60,
        )
        assert proc.returncode == 0, proc.stderr
    finally:
        router.stop()
        proxy.send_signal(2)
        proxy.wait(timeout=10)
    rows = recorded_rows(tmp_path / "received.rrd")
    assert _rows(rows, "/view/dropped/raw"), "the view's own counts reached the viewer"


@pytest.mark.skipif(bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")),
                    reason="with a display --spawn would open a window")
def test_spawn_without_a_display_is_one_clear_error():
    proc = subprocess.run([GEARMON, "view", "--spawn", "--grpc-port", str(free_port()),
                           "--connect", f"tcp/127.0.0.1:{free_port()}"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert unstamped(proc.stderr.splitlines()[-1]).startswith("gearmon view: error: the native Rerun viewer (is there a display?")


def test_the_view_publishes_its_own_status_with_its_drop_counts(live_run):
    import json

    tmp, *_ = live_run
    statuses = [json.loads(m.data) for m in RecordingReader(str(tmp / "run.mcap")).messages()
                if m.topic == "gearmon/gb1/status"]
    own = [s for s in statuses if s["role"] == "view"]
    assert own and own[-1]["state"] == "running"
    assert {"accepted", "dropped_raw", "dropped_events", "rejected"} <= set(own[-1]["counters"])
    assert own[-1]["counters"]["accepted"] > 0
