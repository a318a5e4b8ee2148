"""Loss in the chain sim -> router -> monitor and recorder, counted by sample index at the receivers.

Under sustained load (the simulator as fast as the chain goes) not one sample is lost: the
recording holds every index from 0 to the end, the monitor counted every sample and no gap, and the
recorder holds every feature the monitor published. When a consumer cannot keep up (here: stopped
outright with SIGSTOP), blocking congestion control makes the chain wait for it instead of dropping,
and the producer reports it: the simulator counts its chunks that went out late.
"""

from __future__ import annotations

import signal
import time

import zenoh

from schemas.messages import NodeStatus
from test_faults import FS, accel_chunks, holes
from test_reliability_harness import Node, Traffic, client_config, free_port, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

WINDOW = 2800


class Chain:
    """Router, monitor and recorder running, and a session watching statuses; the sim comes later."""

    def __init__(self, tmp_path, port: int, small_socket_buffers: bool = False):
        self.tmp, self.port = tmp_path, port
        # Router, recorder and simulator with 64 kB TCP buffers, so that a stalled recorder's backlog
        # cannot hide in the kernel (loopback buffers here grow to 32 MB: more than a test's whole stream).
        self.buffers: list[str] = []
        if small_socket_buffers:
            cfg = tmp_path / "small-buffers.json5"
            cfg.write_text('{transport: {link: {tcp: {so_sndbuf: 65536, so_rcvbuf: 65536}}}}')
            self.buffers = ["--zenoh-config", str(cfg)]
        self.connect = ["--connect", f"tcp/127.0.0.1:{port}"]
        self.out = tmp_path / "run.mcap"
        self.statuses: list[NodeStatus] = []

    def __enter__(self) -> "Chain":
        self.router = Node(["router", "--listen", f"tcp/127.0.0.1:{self.port}", *self.buffers], self.tmp).start()
        assert wait_for(lambda: "listening" in self.router.stderr(), 10), self.router.stderr()
        self.session = zenoh.open(client_config(self.port))
        self.session.declare_subscriber("gearmon/g1/status", lambda s: self.statuses.append(
            NodeStatus.model_validate_json(s.payload.to_bytes())))
        self.traffic = Traffic(self.session)
        self.monitor = Node(["monitor", "--gearbox", "g1", "--state-dir", str(self.tmp / "state"), *self.connect],
                            self.tmp).start()
        self.recorder = Node(["record", "--out", str(self.out), "--state-timeout", "0.1", *self.connect,
                              *self.buffers], self.tmp).start()
        # Both consumers subscribed before anything is published: the recorder takes gearmon/** (a
        # probe key only it matches), the monitor gearmon/g1/*.
        probe = self.session.declare_publisher("gearmon/probe/accel")
        accel = self.session.declare_publisher("gearmon/g1/tach")
        assert wait_for(lambda: probe.matching_status.matching, 30), self.recorder.stderr()
        assert wait_for(lambda: any(True for _ in self.session.liveliness().get("gearmon/node/monitor/*", timeout=1.0)),
                        30), self.monitor.stderr()
        assert wait_for(lambda: accel.matching_status.matching, 30)
        probe.undeclare()
        accel.undeclare()
        return self

    def last_status(self, role: str) -> NodeStatus | None:
        mine = [s for s in self.statuses if s.role == role]
        return mine[-1] if mine else None

    def __exit__(self, *exc) -> None:
        codes = {"monitor": self.monitor.stop(), "recorder": self.recorder.stop()}
        self.session.close()
        self.router.stop()
        assert codes == {"monitor": 0, "recorder": 0}, (codes, self.monitor.stderr(), self.recorder.stderr())

    def sim(self, *args: str) -> Node:
        # The small buffers for the simulator too: else its own socket (the kernel lets it grow to
        # 4 MB) takes 3 s of its output at 8x before a put has to wait.
        return Node(["sim", "--gearbox", "g1", *args, *self.connect, *self.buffers], self.tmp).start()

    def wait_monitor_done(self, total: int, timeout: float = 60) -> NodeStatus:
        assert wait_for(lambda: (s := self.last_status("monitor")) is not None and s.last_index == total - 1,
                        timeout), (self.last_status("monitor"), self.monitor.stderr())
        return self.last_status("monitor")


def cpu_still(pid: int, seconds: float) -> bool:
    """Whether the main thread of process ``pid`` (where a node's loop puts its messages) used no
    CPU time over the next ``seconds`` (zenoh's own threads may)."""
    def ticks() -> int:
        fields = open(f"/proc/{pid}/task/{pid}/stat").read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime

    before = ticks()
    time.sleep(seconds)  # the span observed, not a wait for something to happen
    return ticks() == before


def features_recorded(path) -> int:
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts, channels = summary.statistics.channel_message_counts, summary.channels
    return sum(n for cid, n in counts.items() if channels[cid].topic == "gearmon/g1/feature")


def check_nothing_lost(chain: Chain, total: int) -> NodeStatus:
    status = chain.wait_monitor_done(total)
    assert status.counters["samples"] == total
    assert status.counters["gaps"] == 0 and status.counters["missed_samples"] == 0
    assert status.counters["rejected"] == 0
    return status


def test_sustained_load_loses_no_sample(tmp_path):
    duration = 20.0
    total = round(duration * FS)
    with Chain(tmp_path, free_port()) as chain:
        started = time.monotonic()
        sim = chain.sim("--speed", "max", "--duration", str(duration))
        assert sim.wait(120) == 0, sim.stderr()
        took = time.monotonic() - started
        status = check_nothing_lost(chain, total)
        assert chain.traffic.recorder_has_all(), chain.traffic.last("record")
    chunks = accel_chunks(chain.out)
    assert chunks[0][0] == 0 and not holes(chunks) and chunks[-1][0] + chunks[-1][1] == total
    windows = total // WINDOW
    assert status.counters["windows"] == windows
    assert features_recorded(chain.out) == windows
    print(f"sustained load: {total} samples ({duration / took:.1f}x real time) through router, monitor and "
          f"recorder in {took:.1f} s: 0 lost at the recorder, 0 at the monitor, {windows}/{windows} features recorded")


def test_a_consumer_that_cannot_keep_up_slows_the_chain_and_is_reported(tmp_path):
    duration, speed, pause = 48.0, 8.0, 4.0  # up to 4 s at 8x: ~4 MB of samples, more than the buffers hold
    total = round(duration * FS)
    with Chain(tmp_path, free_port(), small_socket_buffers=True) as chain:
        sim = chain.sim("--speed", str(speed), "--duration", str(duration))
        # Once the samples flow (a slow start-up on a loaded machine must not eat the pause).
        assert wait_for(lambda: (s := chain.last_status("sim")) is not None and s.counters["samples"] > 0, 30), \
            sim.stderr()
        chain.recorder.signal(signal.SIGSTOP)  # the recorder stops reading: its buffers fill up
        stalled = time.monotonic()
        # Until the simulator is seen blocked behind it (its main thread's CPU time stands still
        # for 0.4 s: it waits in a put), then half a second more, so that its next chunks are late; never past
        # `pause` in all, under the router's 5 s wait_before_close (beyond it the router would drop
        # the recorder's link instead of waiting).
        blocked = wait_for(lambda: cpu_still(sim.pid, 0.4), pause - 0.5, period=0.0)
        held = time.monotonic()
        wait_for(lambda: time.monotonic() - held > 0.5 or time.monotonic() - stalled > pause, pause)
        chain.recorder.signal(signal.SIGCONT)
        stall = time.monotonic() - stalled
        assert blocked, "the simulator never waited for the stalled recorder"
        assert sim.wait(120) == 0, sim.stderr()
        check_nothing_lost(chain, total)
        sim_status = chain.last_status("sim")
        assert chain.traffic.recorder_has_all(), chain.traffic.last("record")
    chunks = accel_chunks(chain.out)
    assert chunks[0][0] == 0 and not holes(chunks) and chunks[-1][0] + chunks[-1][1] == total
    late = sim_status.counters["late_chunks"]
    assert sim_status.state == "stopped" and late > 0, sim_status
    print(f"recorder stopped {stall:.1f} s: nothing lost anywhere; the simulator reported {late} of "
          f"{sim_status.counters['chunks']} chunks late")


def test_a_recorder_with_a_tiny_inbox_records_every_sample_and_stops_cleanly_when_full(tmp_path):
    # An inbox of 2 messages: the recorder's callback blocks almost at once, and the simulators
    # at full speed are paced by it (blocking congestion control) instead of its memory growing.
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    out = tmp_path / "tiny.mcap"
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10), router.stderr()
        with zenoh.open(client_config(port)) as session:
            recorder = Node(["record", "--out", str(out), "--inbox", "2", "--state-timeout", "0", *connect],
                            tmp_path).start()
            assert wait_for(lambda: any(True for _ in session.liveliness().get("gearmon/node/record/*", timeout=1.0)),
                            30), recorder.stderr()
            done = Node(["sim", "--gearbox", "g1", "--speed", "max", "--duration", "2", *connect], tmp_path,
                        name="sim-g1").start()
            assert done.wait(60) == 0, done.stderr()
            # Then SIGINT while a publisher at full speed keeps the inbox full: no hang at shutdown.
            traffic = Traffic(session)
            with Node(["sim", "--gearbox", "g2", "--speed", "max", *connect], tmp_path, name="sim-g2") as busy:
                # The recorder busy with g2 (its status counts g2's chunks), the inbox full.
                assert wait_for(lambda: (s := traffic.last("record", "g2")) is not None and s.counters["chunks"] > 200,
                                60), busy.stderr()
                stopped = time.monotonic()
                recorder.signal(signal.SIGINT)
                code = recorder.wait(20)
                took = time.monotonic() - stopped
    assert code == 0, recorder.stderr()
    g1 = accel_chunks(out, "g1")
    assert not holes(g1) and g1[0][0] == 0 and sum(n for _, n in g1) == round(2 * FS)
    g2 = accel_chunks(out, "g2")
    assert g2 and g2[0][0] == 0 and not holes(g2)
    print(f"inbox of 2: all {sum(n for _, n in g1)} samples of g1 recorded; SIGINT with a full-speed "
          f"publisher: exit 0 after {took * 1000:.0f} ms, {sum(n for _, n in g2)} samples of g2 recorded without a hole")


def test_a_recorder_stalled_past_the_routers_patience_reports_exactly_what_it_lost(tmp_path):
    # A router waits for a subscriber that does not read at most wait_before_close (zenoh's default
    # 5 s; 1 s here), then closes that link and drops what it queued for it: the samples are gone.
    # The recorder must say so the moment the stream resumes, with the exact hole, in one stderr
    # line and in its status. 64 kB socket buffers (router and recorder), so that the stall is felt
    # at once instead of hiding in the kernel's loopback buffers.
    patience = tmp_path / "patience.json5"
    patience.write_text("{transport: {link: {tcp: {so_sndbuf: 65536, so_rcvbuf: 65536}, "
                        "tx: {queue: {congestion_control: {block: {wait_before_close: 1000000}}}}}}}")
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    out = tmp_path / "stalled.mcap"
    statuses: list[NodeStatus] = []
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}", "--zenoh-config", str(patience)], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 20), router.stderr()
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber("gearmon/g1/status", lambda s: statuses.append(
                NodeStatus.model_validate_json(s.payload.to_bytes())))
            recorder = Node(["record", "--out", str(out), "--keys", "gearmon/g1/**", "--state-timeout", "0",
                             "--status-period", "0.5", "--zenoh-config", str(patience), *connect], tmp_path).start()
            assert wait_for(lambda: any(True for _ in session.liveliness().get("gearmon/node/record/*", timeout=1.0)),
                            30), recorder.stderr()
            sim = Node(["sim", "--gearbox", "g1", "--speed", "8", "--duration", "60", *connect], tmp_path).start()
            recorded = lambda: [s for s in statuses if s.role == "record"]  # noqa: E731
            assert wait_for(lambda: recorded() and recorded()[-1].counters["samples"] > 0, 30), recorder.stderr()
            recorder.signal(signal.SIGSTOP)
            # Stalled until the router has given up on it: the simulator's chunks flow again.
            sim_chunks = lambda: (s := [x for x in statuses if x.role == "sim"]) and s[-1].counters["chunks"]  # noqa: E731
            before = sim_chunks()
            assert wait_for(lambda: sim_chunks() > before + 2000, 60), sim.stderr()
            recorder.signal(signal.SIGCONT)
            resumed = time.monotonic()
            assert wait_for(lambda: "lost" in recorder.stderr(), 30), recorder.stderr()
            noticed = time.monotonic() - resumed
            assert wait_for(lambda: recorded()[-1].counters["gaps"] >= 1, 10), recorded()[-1]
            status = recorded()[-1]
            assert sim.wait(120) == 0, sim.stderr()
            assert recorder.stop() == 0, recorder.stderr()
    lines = [line for line in recorder.stderr().splitlines() if " lost " in line]
    chunks = accel_chunks(out)
    gaps = holes(chunks)
    assert len(gaps) == 1 and len(lines) == 1, (gaps, lines)
    expected, got = gaps[0]
    missing = got - expected
    # The line and the status give the same hole as the file: gearbox, index range, samples, seconds.
    assert f"lost {missing} samples of g1 ({missing / FS:.3f} s of signal): indices {expected}..{got - 1}" in lines[0]
    assert (status.counters["gaps"], status.counters["missed_samples"]) == (1, missing), status
    assert status.faults and status.faults[-1] in lines[0]
    print(f"recorder stalled past the router's wait_before_close: {missing} samples ({missing / FS:.2f} s) lost, "
          f"reported {noticed:.2f} s after it resumed, the same hole as in the file")
