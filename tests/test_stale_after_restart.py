"""After a restart, the monitor watches the gearboxes of its saved state too: one whose sensor died
while the monitor was down, and never comes back, is a 'stale' sensor fault like a sensor that dies
while the monitor runs. Real nodes as subprocesses on 127.0.0.1."""

from __future__ import annotations

import shutil
import time

import zenoh

from schemas.messages import NodeStatus
from test_reliability_harness import Node, client_config, free_port, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

STALE_AFTER = 1.0


def connect(port: int) -> list[str]:
    return ["--connect", f"tcp/127.0.0.1:{port}"]


def test_a_saved_gearbox_that_never_returns_after_a_restart_is_reported_stale(tmp_path):
    port = free_port()
    state = tmp_path / "state"
    statuses: list[tuple[float, NodeStatus]] = []

    def monitor(name: str) -> Node:
        return Node(["monitor", "--gearbox", "g*", "--stale-after", str(STALE_AFTER), "--learn", "5",
                     "--state-dir", str(state), *connect(port)], tmp_path, name=name)

    def of(gearbox: str, since: float) -> list[tuple[float, NodeStatus]]:
        return [(t, s) for t, s in list(statuses) if s.role == "monitor" and s.gearbox == gearbox and t >= since]

    def clean(gearbox: str, since: float = 0.0) -> bool:
        return any(s.counters["windows"] > 0 and not s.sensor_fault for _, s in of(gearbox, since))

    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10), router.stderr()
        with zenoh.open(client_config(port)) as session:
            session.declare_subscriber("gearmon/*/status", lambda s: statuses.append(
                (time.monotonic(), NodeStatus.model_validate_json(s.payload.to_bytes()))))
            with Node(["sim", "--gearbox", "g1", "--speed", "2", *connect(port)], tmp_path, name="sim-g1") as dying, \
                    Node(["sim", "--gearbox", "g2", "--speed", "2", *connect(port)], tmp_path, name="sim-g2"):
                first = monitor("monitor-1").start()
                # g3's sensor ends its stream on purpose (a 'stopped' status) while the first monitor runs.
                ending = Node(["sim", "--gearbox", "g3", "--speed", "2", "--duration", "6", *connect(port)],
                              tmp_path, name="sim-g3").start()
                assert wait_for(lambda: clean("g1") and clean("g2") and clean("g3"), 120), first.stderr()
                assert ending.wait(60) == 0, ending.stderr()
                assert first.stop() == 0, first.stderr()  # saves both gearboxes' state
                # While the monitor is down, g1's sensor dies (no 'stopped' status: killed outright).
                dying.proc.kill()
                dying.wait(10)
                # A saved gearbox outside the monitor's pattern is not watched.
                shutil.copy(state / "g1.state.json", state / "h1.state.json")
                restarted = time.monotonic()
                second = monitor("monitor-2").start()
                assert wait_for(lambda: any(s.sensor_fault for _, s in of("g1", restarted)), 30), second.stderr()
                t_fault, fault = next((t, s) for t, s in of("g1", restarted) if s.sensor_fault)
                # The restored stream's first status (at start, before the fault) says when it started watching.
                first = of("g1", restarted)[0][1]
                assert any(f.startswith("stale: no accel for") for f in fault.faults), fault.faults
                assert fault.counters["silences"] == 1
                assert fault.counters["windows"] > 0  # the saved counters: the stream was restored, not new
                # The live gearbox is untouched meanwhile: watched for twice --stale-after past the fault.
                assert wait_for(lambda: any(t >= t_fault + 2 * STALE_AFTER for t, _ in of("g2", restarted)), 30)
                # (its fault after the restart is the outage, a gap, cleared by its next full window)
                assert clean("g2", restarted), second.stderr()
                assert not any(f.startswith("stale") for _, s in of("g2", restarted) for f in s.faults), of("g2", restarted)
                assert all(s.counters["silences"] == 0 for _, s in of("g2", restarted))
                assert of("h1", restarted) == []
                # The stream that ended on purpose is restored, and its silence is no fault.
                assert "g3: resumed from" in second.stderr()
                assert not any(f.startswith("stale") for _, s in of("g3", restarted) for f in s.faults), of("g3", restarted)
                assert "g1: resumed from" in second.stderr() and "h1" not in second.stderr()
                assert second.stop() == 0, second.stderr()
    # As the monitor published them (wall_time_s): a delivery held up on a loaded machine can bring
    # both statuses to the observer at once, which says nothing of the monitor's timing.
    noticed = fault.wall_time_s - first.wall_time_s
    # Not before --stale-after after the stream was restored; then within a watchdog turn (0.25 s),
    # bounded at 2.5 s for a loaded machine.
    assert STALE_AFTER - 0.3 <= noticed < 2.5, noticed
    print(f"saved gearbox whose sensor never returned: stale {noticed * 1000:.0f} ms after the restarted "
          f"monitor's first status for it ({t_fault - restarted:.2f} s after the process was started)")
