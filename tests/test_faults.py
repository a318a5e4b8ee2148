"""Faults of the running system, each provoked for real on 127.0.0.1: the router killed and restarted
mid-run, a recorder killed with SIGKILL, a node dying, an output that cannot be written or a disk
that fills up.

Recordings are read back with the independent ``mcap`` reader; acceleration chunks are decoded with
schemas.accel_chunk and checked sample index by sample index.
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path

import pytest
import zenoh
from mcap.exceptions import McapError
from mcap.stream_reader import StreamReader

from schemas import accel_chunk, accel_protobuf
from schemas.messages import NodeStatus
from test_reliability_harness import Node, client_config, free_port, on_tmpfs, run_gearmon, tmpfs_available, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

FS = 30800.0


def accel_chunks(path: Path, gearbox: str | None = None) -> list[tuple[int, int]]:
    """(first_index, n_samples) of every accel message (of ``gearbox``, if given) readable in
    ``path``, truncated or not."""
    topic = "/accel" if gearbox is None else f"/{gearbox}/accel"
    chunks: list[tuple[int, int]] = []
    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                kind = type(record).__name__
                if kind == "Channel":
                    channels[record.id] = record.topic
                elif kind == "Message" and channels.get(record.channel_id, "").endswith(topic):
                    chunk = accel_chunk.decode(accel_protobuf.to_wire(record.data))  # stored as protobuf
                    chunks.append((chunk.first_index, chunk.samples.size))
        except (McapError, EOFError, ValueError):
            pass  # a truncated tail: everything before it was read
    return sorted(chunks)


def holes(chunks: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """(expected index, got index) wherever the next chunk does not start where the last ended."""
    out = []
    for (a, n), (b, _) in zip(chunks, chunks[1:]):
        if b != a + n:
            out.append((a + n, b))
    return out


def router(port: int, workdir: Path, name: str = "router") -> Node:
    return Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], workdir, name=name)


def connect(port: int) -> list[str]:
    return ["--connect", f"tcp/127.0.0.1:{port}"]


def test_router_restarted_mid_run_nodes_reconnect_and_the_gap_is_reported(tmp_path):
    port = free_port()
    out = tmp_path / "run.mcap"
    # 12 s of wall time: the stream outlasts the reconnections (zenoh's back-off reaches 4 s), so the
    # outage is a hole inside it, not its end.
    duration, speed = 60.0, 5.0
    first = router(port, tmp_path, "router-1").start()
    try:
        assert wait_for(lambda: "listening" in first.stderr(), 10), first.stderr()
        with Node(["record", "--out", str(out), "--keys", "gearmon/g1/accel", "--flush-interval", "0.2",
                   "--state-timeout", "0.1", *connect(port)], tmp_path) as recorder:
            seen: list[int] = []
            with zenoh.open(client_config(port)) as observer:
                probe = observer.declare_publisher("gearmon/g1/accel")
                assert wait_for(lambda: probe.matching_status.matching, 30), recorder.stderr()  # recorder subscribed
                probe.undeclare()
                observer.declare_subscriber("gearmon/g1/accel", lambda s: seen.append(1))
                sim = Node(["sim", "--gearbox", "g1", "--speed", str(speed), "--duration", str(duration),
                            *connect(port)], tmp_path).start()
                # Kill the router once the stream has flowed for a second, however slow the start-up.
                chunks_per_s = speed * FS / 308
                assert wait_for(lambda: len(seen) >= chunks_per_s, 30), sim.stderr()
            first.proc.kill()  # the router dies outright, links drop
            first.wait(10)
            time.sleep(1.0)  # the outage
            second = router(port, tmp_path, "router-2").start()
            try:
                assert sim.wait(timeout=duration / speed + 30) == 0, sim.stderr()
                # Until the recorder's own status says it has the stream's last sample.
                total = round(duration * FS)
                with zenoh.open(client_config(port)) as observer:
                    done = threading.Event()
                    seen_statuses = []

                    def on_status(sample) -> None:
                        status = NodeStatus.model_validate_json(sample.payload.to_bytes())
                        seen_statuses.append(status)
                        if status.role == "record" and status.last_index == total - 1:
                            done.set()

                    observer.declare_subscriber("gearmon/g1/status", on_status)
                    assert done.wait(60), (recorder.stderr(), seen_statuses[-3:])
                assert recorder.alive(), recorder.stderr()
            finally:
                recorder.stop()
                second.stop()
    finally:
        first.stop()
    chunks = accel_chunks(out)
    total = round(duration * FS)
    assert chunks, recorder.stderr()
    gaps = holes(chunks)
    # The outage is one hole in the stream; the stream resumes after it and runs to the end.
    assert len(gaps) == 1, gaps
    expected, got = gaps[0]
    missing_s = (got - expected) / FS
    assert 0.5 * speed <= missing_s <= 6.0 * speed, missing_s
    assert chunks[-1][0] + chunks[-1][1] == total
    # gearmon inspect reports the same gap.
    report = json.loads(run_gearmon(["inspect", str(out), "--json"], tmp_path).stdout)
    accel = [c for c in report["channels"] if c["topic"] == "gearmon/g1/accel"][0]
    assert accel["gaps"] == 1 and accel["missing_samples"] == got - expected
    print(f"router outage: {missing_s:.2f} sensor s missing ({missing_s / speed:.2f} wall s), "
          f"{len(chunks)} chunks recorded, resumed at sample {got}")


def test_recorder_killed_with_sigkill_file_reads_back_with_bounded_loss(tmp_path):
    port = free_port()
    out = tmp_path / "killed.mcap"
    flush = 0.5
    with router(port, tmp_path) as rt:
        assert wait_for(lambda: "listening" in rt.stderr(), 10)
        received: list[tuple[int, int]] = []
        with zenoh.open(client_config(port)) as observer:
            recorder = Node(["record", "--out", str(out), "--keys", "gearmon/g1/accel", "--flush-interval",
                             str(flush), "--state-timeout", "0.1", *connect(port)], tmp_path).start()
            # The recorder declares its token once subscribed: no fixed wait, however slow its start-up.
            assert wait_for(lambda: any(True for _ in observer.liveliness().get("gearmon/node/record/*", timeout=1.0)),
                            30), recorder.stderr()
            observer.declare_subscriber(
                "gearmon/g1/accel",
                lambda s: received.append(_index(s.payload.to_bytes())),
            )
            with Node(["sim", "--gearbox", "g1", "--speed", "2", "--duration", "60", *connect(port)], tmp_path) as sim:
                # Kill once the stream has flowed for 3 s (several flushes), however slow the start-up.
                assert wait_for(lambda: len(received) >= 3 * 2 * FS / 308, 60), sim.stderr()
                recorder.proc.kill()
                killed_at = len(received)
                recorder.wait(10)
    # The file reads back as far as it was flushed ...
    chunks = accel_chunks(out)
    assert chunks and not holes(chunks)
    # ... and loses at most what arrived in the last flush interval (plus one chunk in flight).
    lost = killed_at - len(chunks)
    chunk_rate = 2 * FS / 308  # chunks per wall second at --speed 2
    assert 0 <= lost <= (flush + 0.5) * chunk_rate, (lost, killed_at, len(chunks))
    # gearmon recover turns it into an indexed file the seeking reader accepts.
    fixed = tmp_path / "fixed.mcap"
    result = run_gearmon(["recover", str(out), str(fixed)], tmp_path)
    assert result.returncode == 0, result.stderr
    from mcap.reader import make_reader

    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    assert sum(summary.statistics.channel_message_counts.values()) >= len(chunks)
    print(f"SIGKILL: {killed_at} chunks seen by a live subscriber, {len(chunks)} in the file "
          f"({lost} lost, {lost / chunk_rate:.2f} s at flush interval {flush} s)")


def _index(payload: bytes) -> tuple[int, int]:
    chunk = accel_chunk.decode(payload)
    return chunk.first_index, chunk.samples.size


def test_a_killed_node_is_noticed_within_seconds_by_liveliness(tmp_path):
    port = free_port()
    with router(port, tmp_path) as rt:
        assert wait_for(lambda: "listening" in rt.stderr(), 10)
        events: list[tuple[float, str, str]] = []
        with zenoh.open(client_config(port)) as observer:
            observer.liveliness().declare_subscriber(
                "gearmon/node/**",
                lambda s: events.append((time.monotonic(), str(s.kind), str(s.key_expr))),
            )
            sim = Node(["sim", "--gearbox", "g1", "--speed", "1", *connect(port)], tmp_path).start()
            assert wait_for(lambda: any("PUT" in k for _, k, _ in events), 20), sim.stderr()
            killed = time.monotonic()
            sim.proc.kill()
            sim.wait(10)
            assert wait_for(lambda: any("DELETE" in k for _, k, _ in events), 15), events
    noticed = next(t for t, k, _ in events if "DELETE" in k) - killed
    assert noticed < 5.0
    print(f"killed sim noticed after {noticed * 1000:.0f} ms")


@pytest.mark.parametrize(
    ("mount_options", "reason"),
    [("size=256k", "No space left on device"), ("ro", "Read-only file system")],
    ids=["disk-fills-mid-run", "read-only"],
)
def test_recorder_on_a_full_or_read_only_disk_exits_with_a_clear_error(tmp_path, mount_options, reason):
    disk = tmp_path / "disk"
    if not tmpfs_available(disk):
        pytest.skip("needs root and util-linux unshare to mount a small tmpfs")
    port = free_port()
    out = disk / "run.mcap"
    with router(port, tmp_path) as rt:
        assert wait_for(lambda: "listening" in rt.stderr(), 10)
        with Node(["sim", "--gearbox", "g1", "--speed", "5", "--duration", "60", *connect(port)], tmp_path) as sim:
            recorder = Node(["record", "--out", str(out), "--flush-interval", "0.2", "--state-timeout", "0.1",
                             *connect(port)], tmp_path, wrap=on_tmpfs(disk, mount_options)).start()
            started = time.monotonic()
            code = recorder.wait(timeout=30)
            took = time.monotonic() - started
            if code is None:
                recorder.stop()
                pytest.fail(f"the recorder hung on a {mount_options} disk: {recorder.stderr()}")
            assert sim.alive(), "the publisher is not held up by a failing recorder"
    lines = [line for line in recorder.stderr().splitlines() if "error" in line]
    assert code not in (0, None)
    assert len(lines) == 1 and reason in lines[0] and str(out) in lines[0], recorder.stderr()
    assert "Traceback" not in recorder.stderr()
    print(f"{mount_options}: recorder exited {code} after {took:.2f} s: {lines[0]}")


def test_monitor_killed_and_restarted_resumes_from_its_saved_baseline_and_charts(tmp_path):
    from schemas.messages import ChartPoint, FeatureSample, MonitorState

    port = free_port()
    state = tmp_path / "state"
    settings = tmp_path / "gearmon.toml"
    settings.write_text("[monitor]\nsave_period = 0.3\n")
    monitor_args = ["monitor", "--gearbox", "g1", "--state-dir", str(state), "--config", str(settings), *connect(port)]
    features: list[FeatureSample] = []
    charts: list[ChartPoint] = []
    with router(port, tmp_path) as rt:
        assert wait_for(lambda: "listening" in rt.stderr(), 10)
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber("gearmon/g1/feature", lambda s: features.append(
                FeatureSample.model_validate_json(s.payload.to_bytes())))
            session.declare_subscriber("gearmon/g1/chart/ewma", lambda s: charts.append(
                ChartPoint.model_validate_json(s.payload.to_bytes())))

            def saved_state() -> MonitorState:
                replies = [r.ok for r in session.get("gearmon/g1/state", timeout=3.0) if r.ok]
                assert len(replies) == 1
                return MonitorState.model_validate_json(replies[0].payload.to_bytes())

            first = Node(monitor_args, tmp_path, name="monitor-1").start()
            assert wait_for(lambda: any(True for _ in session.liveliness().get("gearmon/node/monitor/*", timeout=1.0)),
                            30), first.stderr()
            with Node(["sim", "--gearbox", "g1", "--speed", "4", "--duration", "60", *connect(port)], tmp_path) as sim:
                assert wait_for(lambda: len(charts) >= 20, 60), first.stderr()
                before = saved_state()
                # At least one periodic save after the state we compare against.
                saved = lambda: json.loads((state / "g1.state.json").read_text())["counters"]["windows"]  # noqa: E731
                assert wait_for(lambda: saved() > before.counters["windows"], 30), first.stderr()
                first.proc.kill()
                first.wait(10)
                charts_before = list(charts)
                saved_file = json.loads((state / "g1.state.json").read_text())
                time.sleep(1.0)  # the outage
                second = Node(monitor_args, tmp_path, name="monitor-2").start()
                try:
                    assert wait_for(lambda: len(charts) >= len(charts_before) + 10, 60), second.stderr()
                    after = saved_state()
                finally:
                    assert second.stop() == 0, second.stderr()
                assert sim.alive()
    # The restarted monitor resumed: the same baseline, no phase I again, the window count and the
    # chart going on from where the saved state left them, the outage counted as a gap.
    assert "resumed from" in second.stderr() and "baseline learned" not in second.stderr(), second.stderr()
    assert after.baseline == before.baseline and after.phase == "monitoring"
    resumed = charts[len(charts_before):]
    last = charts_before[-1]
    # Charting goes on after the outage in sensor time, and so does the window index: the windows
    # charted between the last save and the kill keep theirs, none is numbered twice.
    assert resumed[0].window_start_s > last.window_start_s
    saved_windows = saved_file["counters"]["windows"]
    assert saved_windows <= last.window_index + 1
    indices = [c.window_index for c in charts]
    assert all(b > a for a, b in zip(indices, indices[1:])), indices
    # The first window after the outage is numbered by where its samples would have put it.
    assert resumed[0].window_index == round(resumed[0].window_start_s * FS) // 2800
    assert all(f.phase == "monitoring" for f in features[-len(resumed):])
    assert after.counters["windows"] > saved_windows >= 30 + 20 - 1
    assert after.counters["gaps"] >= 1 and after.counters["missed_samples"] > 0
    print(f"monitor SIGKILLed after window {last.window_index} ({last.window_end_s:.2f} s), resumed at "
          f"{resumed[0].window_start_s:.2f} s with window index {resumed[0].window_index} (last save at "
          f"{saved_windows} windows, none reused), same baseline, "
          f"{after.counters['missed_samples']} samples counted missing")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_node_waiting_for_its_router_stops_on_a_signal(tmp_path, sig):
    """Clients wait for their router without limit; Ctrl-C or `docker stop` must still stop them."""
    port = free_port()  # no router there
    node = Node(["alarms", *connect(port)], tmp_path).start()
    # Well inside zenoh.open, waiting: it says so.
    assert wait_for(lambda: "waiting for the router" in node.stderr(), 30), node.stderr()
    assert node.alive(), node.stderr()
    signalled = time.monotonic()
    node.signal(sig)
    code = node.wait(10)
    took = time.monotonic() - signalled
    assert code == 130, (code, node.stderr())
    assert "Traceback" not in node.stderr() and "error" not in node.stderr()
    print(f"{sig.name} while waiting for the router: exit {code} after {took * 1000:.0f} ms")


def test_every_node_shows_its_liveliness(tmp_path):
    """Each running node holds a token gearmon/node/<role>/<id>, so any of them dying is noticed."""
    port = free_port()
    roles = {"sim": ["--gearbox", "g1"], "monitor": ["--state-dir", str(tmp_path / "state")],
             "record": ["--out", str(tmp_path / "run.mcap")], "alarms": [],
             "view": ["--headless", "--save", str(tmp_path / "view.rrd")]}
    with router(port, tmp_path) as rt:
        assert wait_for(lambda: "listening" in rt.stderr(), 10)
        nodes = [Node([role, *args, *connect(port)], tmp_path).start() for role, args in roles.items()]
        with zenoh.open(client_config(port)) as session:
            def alive() -> set[str]:
                return {str(r.ok.key_expr).split("/")[2] for r in session.liveliness().get("gearmon/node/**", timeout=1.0)
                        if r.ok}
            assert wait_for(lambda: alive() == set(roles), 60), (alive(), [n.stderr()[-300:] for n in nodes])
        for node in nodes:
            assert node.stop() == 0, node.stderr()


def test_a_dead_sensor_is_a_stale_sensor_fault_of_its_gearbox_only_cleared_when_data_resumes(tmp_path):
    from schemas.messages import NodeStatus

    port = free_port()
    statuses: list[tuple[float, NodeStatus]] = []
    with router(port, tmp_path) as rt:
        assert wait_for(lambda: "listening" in rt.stderr(), 10)
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber("gearmon/*/status", lambda s: statuses.append(
                (time.monotonic(), NodeStatus.model_validate_json(s.payload.to_bytes()))))

            def monitor_status(gearbox: str, since: float = 0.0) -> list[NodeStatus]:
                return [m for t, m in list(statuses) if m.role == "monitor" and m.gearbox == gearbox and t >= since]

            def clean(gearbox: str, since: float = 0.0) -> bool:
                return any(s.counters["windows"] > 0 and not s.sensor_fault for s in monitor_status(gearbox, since))

            def sim(gearbox: str) -> Node:
                return Node(["sim", "--gearbox", gearbox, "--speed", "1", *connect(port)], tmp_path, name=f"sim-{gearbox}")

            with Node(["monitor", "--stale-after", "1", "--learn", "5", "--state-dir", str(tmp_path / "state"),
                       *connect(port)], tmp_path) as monitor, sim("g1") as dying, sim("g2") as ending:
                assert wait_for(lambda: clean("g1") and clean("g2"), 60), monitor.stderr()
                killed = time.monotonic()
                dying.proc.kill()
                dying.wait(10)
                assert wait_for(lambda: any(s.sensor_fault for s in monitor_status("g1", killed)), 10), monitor.stderr()
                noticed = next(t for t, s in statuses if s.role == "monitor" and s.gearbox == "g1" and t >= killed
                               and s.sensor_fault) - killed
                fault = next(s for s in monitor_status("g1", killed) if s.sensor_fault)
                assert any(f.startswith("stale") for f in fault.faults), fault.faults
                assert fault.counters["silences"] == 1
                # The live gearbox is untouched meanwhile: two of its statuses since, both clean.
                assert wait_for(lambda: len(monitor_status("g2", killed)) >= 2, 10), monitor.stderr()
                assert not any(s.sensor_fault for s in monitor_status("g2", killed)), monitor_status("g2", killed)
                resumed = time.monotonic()
                with sim("g1"):
                    assert wait_for(lambda: clean("g1", resumed), 30), monitor.stderr()
                # A simulator stopped on purpose says so ("stopped"): its silence is no dead sensor.
                ended = time.monotonic()
                assert ending.stop() == 0, ending.stderr()
                assert wait_for(lambda: len(monitor_status("g2", ended + 2.0)) >= 1, 10), monitor.stderr()
                assert not any(s.sensor_fault for s in monitor_status("g2", ended)), monitor_status("g2", ended)
    # Not before --stale-after; then the watchdog (every 0.25 s) publishes at once: about 1.25 s at
    # most on an idle machine, bounded here at 2.5 s for a loaded one.
    assert 0.9 <= noticed < 2.5, noticed
    print(f"dead sensor (sim SIGKILLed) reported stale after {noticed * 1000:.0f} ms with --stale-after 1")
