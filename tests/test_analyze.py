"""Offline analysis, and the invariant that ties recording to the monitor: the alarms a monitor
raises live equal the alarms a fresh monitor raises on a replay of the recording, and the alarms
`gearmon analyze` finds in it (same baseline). Real Zenoh over 127.0.0.1 (routers in this
process), nodes as subprocesses stopped with SIGINT: simulator, monitor and recorder; then a
replay into a fresh monitor; then analyze."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import pytest

from schemas import keys
from services.tools.analysis import analyze
from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from services.nodes.up import NodeProcess, free_port
from test_reliability_harness import Traffic, wait_for

ROOT = Path(__file__).resolve().parents[1]
ALARM_SCHEMA = json.loads((ROOT / "schemas" / "json" / "alarm.schema.json").read_text())
FS, WINDOW = 30800.0, 2800
GEARBOX = "gbe"
DURATION, ONSET = 6.0, 3.0
WINDOWS = round(DURATION * FS) // WINDOW  # 66


class Listener:
    """Every feature and alarm of one gearbox, as JSON documents, in arrival order."""

    def __init__(self, session):
        self.features: list[dict] = []
        self.alarms: list[dict] = []
        self._subs = [
            session.declare_subscriber(keys.feature(GEARBOX), lambda s: self.features.append(json.loads(s.payload.to_bytes()))),
            session.declare_subscriber(keys.alarm(GEARBOX), lambda s: self.alarms.append(json.loads(s.payload.to_bytes()))),
        ]

    def wait_windows(self, session, n: int, timeout: float = 60.0) -> None:
        """Until the monitor says (gearmon/<gearbox>/state) it has charted n windows. Features are
        published best effort, so counting them here could fall short under load; alarms are not."""
        deadline = time.monotonic() + timeout
        windows = -1
        while windows < n:
            if time.monotonic() > deadline:
                raise AssertionError(f"{windows} of {n} windows within {timeout} s")
            for reply in session.get(keys.state(GEARBOX), timeout=1.0):
                if reply.ok is not None:
                    windows = json.loads(reply.ok.payload.to_bytes())["counters"].get("windows", -1)
            time.sleep(0.1)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def wait_alive(session, role: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if list(session.liveliness().get(f"gearmon/node/{role}/*", timeout=1.0)):
            return
        time.sleep(0.1)
    raise AssertionError(f"no {role} became alive")


def every_alarm_heard(listener: Listener, traffic: Traffic, timeout: float = 60.0) -> None:
    """Until the monitor's status, once it has charted every window, counts as many alarms as the
    listener received."""
    assert wait_for(lambda: (s := traffic.last("monitor", GEARBOX)) is not None and s.counters["windows"] == WINDOWS
                    and s.counters["alarms"] == len(listener.alarms), timeout), (traffic.last("monitor"), len(listener.alarms))


def essentials(alarms) -> list[tuple]:
    return [(a["chart"], a["feature"], a["window_index"], a["transition"], a["direction"], a["statistic"])
            for a in alarms]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A live run (monitor with a given baseline, recorder, simulator with a crack at 3 s) and a
    replay of its recording into a fresh monitor with the same baseline. Two Zenoh networks, each
    a router in this process, so that the fresh monitor starts beside the live one and sees only
    the replay."""
    from diagnostics.baseline import Baseline

    tmp = tmp_path_factory.mktemp("e2e")
    baseline = tmp / "baseline.json"
    baseline.write_text(Baseline.given(mu0=0.07839, sigma=0.002845).model_dump_json())
    live_net, replay_net = (f"tcp/127.0.0.1:{free_port()}" for _ in range(2))
    nodes = []

    def monitor(router, state):
        return NodeProcess("monitor", "--connect", router, "--gearbox", GEARBOX, "--baseline", str(baseline),
                           "--state-dir", str(tmp / state))

    try:
        with open_session(zenoh_config(mode="router", listen=[live_net])), \
                open_session(zenoh_config(mode="router", listen=[replay_net])), \
                open_session(zenoh_config(connect=[live_net])) as live_session, \
                open_session(zenoh_config(connect=[replay_net])) as replay_session:
            live_listener, replay_listener = Listener(live_session), Listener(replay_session)
            live_traffic, replay_traffic = Traffic(live_session), Traffic(replay_session)
            live_monitor, fresh_monitor = monitor(live_net, "state-live"), monitor(replay_net, "state-replay")
            recorder = NodeProcess("record", "--connect", live_net, "--out", str(tmp / "live.mcap"),
                                   "--keys", f"gearmon/{GEARBOX}/**")
            nodes += [live_monitor, fresh_monitor, recorder]
            wait_alive(live_session, "monitor")
            wait_alive(live_session, "record")
            sim = NodeProcess("sim", "--gearbox", GEARBOX, "--connect", live_net, "--crack", "0.1",
                              "--onset", f"{ONSET:g}", "--duration", f"{DURATION:g}", "--speed", "max")
            nodes.append(sim)
            assert sim.wait(90) == 0
            live_listener.wait_windows(live_session, WINDOWS)
            every_alarm_heard(live_listener, live_traffic)
            assert live_traffic.recorder_has_all(GEARBOX), live_traffic.last("record")
            assert recorder.stop(30) == 0
            assert live_monitor.stop(30) == 0
            live = list(live_listener.alarms)

            wait_alive(replay_session, "monitor")
            replay = NodeProcess("replay", str(tmp / "live.mcap"), "--connect", replay_net, "--speed", "max",
                                 "--keys", f"gearmon/{GEARBOX}/accel", "--keys", f"gearmon/{GEARBOX}/tach")
            nodes.append(replay)
            assert replay.wait(60) == 0
            replay_listener.wait_windows(replay_session, WINDOWS)
            every_alarm_heard(replay_listener, replay_traffic)
            assert fresh_monitor.stop(30) == 0
            replayed = list(replay_listener.alarms)
            live_listener.close()
            replay_listener.close()
    finally:
        for node in reversed(nodes):
            if node.alive():
                node.stop(15)
    return {"live": live, "replayed": replayed, "file": tmp / "live.mcap", "baseline": baseline}


def test_alarms_live_equal_alarms_replayed_equal_alarms_analyzed(recorded):
    live = recorded["live"]
    assert any(a["transition"] == "raised" for a in live), "the 10 % crack must raise an alarm live"
    assert all(a["window_start_s"] >= ONSET for a in live)
    assert essentials(recorded["replayed"]) == essentials(live)

    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "analyze", str(recorded["file"]), "--baseline", str(recorded["baseline"]), "--json"],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    analyzed = [json.loads(line) for line in proc.stdout.splitlines()]
    for alarm in analyzed:
        jsonschema.validate(alarm, ALARM_SCHEMA)
    assert analyzed == live  # the very same messages, field for field
    assert f"{WINDOWS} windows" in proc.stderr


def test_the_recording_holds_the_live_alarms_and_every_sample(recorded):
    from services.recording.inspect import summarize

    summary = summarize(recorded["file"])
    assert summary.complete and not summary.truncated
    channels = {c.topic: c for c in summary.channels}
    accel = channels[keys.accel(GEARBOX)]
    assert (accel.first_sample, accel.end_sample, accel.gaps, accel.overlaps) == (0, round(DURATION * FS), 0, 0)
    assert channels[keys.alarm(GEARBOX)].messages == len(recorded["live"])
    # Features go out best effort (congestion control DROP): under a full-speed burst some may not
    # reach the recorder; alarms are reliable and all arrive.
    assert 0 < channels[keys.feature(GEARBOX)].messages <= WINDOWS


def test_analyze_learns_the_baseline_like_a_monitor_started_with_the_stream(recorded):
    analysis = analyze(recorded["file"])
    result = analysis.gearboxes[GEARBOX]
    assert result.windows == WINDOWS and result.baseline_window == 29
    assert all(a.window_index >= 30 for a in result.alarms)


def test_analyze_bad_input_is_one_clear_line(tmp_path, recorded, capsys):
    from services.cli import main

    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"not an mcap file at all")
    for argv, code in [
        ([str(tmp_path / "missing.mcap")], 2),
        ([str(garbage)], 2),
        ([str(recorded["file"]), "--baseline", str(garbage)], 2),
        ([str(recorded["file"]), "--baseline", str(tmp_path / "missing.json")], 2),
        ([str(recorded["file"]), "--features", "nonsense"], 2),
        ([str(recorded["file"]), "--baseline", str(recorded["baseline"]), "--from-recording"], 2),
    ]:
        with pytest.raises(SystemExit) if code == 2 and "--from-recording" in argv else _no_exit():
            assert main(["analyze", *argv]) == code, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1, (argv, err)


def test_a_truncated_recording_is_analyzed_as_far_as_it_is_readable(tmp_path, recorded, capsys):
    from services.cli import main

    from services.recording.reader import RecordingReader
    from services.recording.writer import RecordingWriter

    # The live recording in small chunks (a flush every 100 messages), then cut in half.
    chunked = tmp_path / "chunked.mcap"
    writer = RecordingWriter(chunked)
    for i, m in enumerate(RecordingReader(recorded["file"]).messages()):
        writer.write(m.channel, m.data, log_time=m.log_time, publish_time=m.publish_time)
        if i % 100 == 99:
            writer.flush()
    writer.close()
    data = chunked.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    # Analysed as far as readable, and the exit code and one stderr line say the file is damaged.
    assert main(["analyze", str(cut), "--baseline", str(recorded["baseline"])]) == 2
    captured = capsys.readouterr()
    assert "truncated" in captured.out
    assert captured.err.count("\n") == 1 and "cut.mcap is truncated" in captured.err
    whole = analyze(recorded["file"]).gearboxes[GEARBOX].samples
    assert 0 < analyze(cut).gearboxes[GEARBOX].samples < whole


class _no_exit:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_from_recording_uses_the_live_monitors_settings_and_baseline(recorded):
    from services.recording.inspect import summarize

    meta = summarize(recorded["file"]).metadata[f"gearmon.monitor_state/{GEARBOX}"]
    assert json.loads(meta["baseline"])["features"]["std"]["mu0"] == 0.07839
    analysis = analyze(recorded["file"], from_recording=True)
    assert [json.loads(a.model_dump_json()) for a in analysis.gearboxes[GEARBOX].alarms] == recorded["live"]
