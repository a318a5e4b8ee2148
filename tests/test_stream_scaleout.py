"""Scale-out on loopback: two chained Zenoh routers, two monitors splitting four gearboxes by key
pattern, simulators and monitors attached to either router. Nothing but zenoh routes between them."""

import time

from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from services.nodes.up import NodeProcess, free_port, wait_for_port
from test_stream import Collector  # the schema-only subscriber, shared


def test_two_chained_routers_and_two_monitors_split_four_gearboxes(tmp_path):
    port_a, port_b = free_port(), free_port()
    a, b = f"tcp/127.0.0.1:{port_a}", f"tcp/127.0.0.1:{port_b}"
    router_a = NodeProcess("router", "--listen", a)
    wait_for_port("127.0.0.1", port_a, process=router_a)
    router_b = NodeProcess("router", "--listen", b, "--connect", a)
    wait_for_port("127.0.0.1", port_b, process=router_b)
    collector = Collector(b)
    monitors = [
        NodeProcess("monitor", "--gearbox", "gb-a*", "--learn", "5", "--connect", b, "--state-dir", tmp_path / "m1"),
        NodeProcess("monitor", "--gearbox", "gb-b*", "--learn", "5", "--connect", a, "--state-dir", tmp_path / "m2"),
    ]
    try:
        with open_session(zenoh_config(connect=[a])) as session:
            deadline = time.monotonic() + 30
            while len(list(session.liveliness().get("gearmon/node/monitor/*", timeout=1.0))) < 2:
                assert time.monotonic() < deadline, "the two monitors did not both become alive"
                time.sleep(0.1)
        # Gearboxes on both routers; a crack from 0.8 s on one gearbox of each monitor.
        plan = {"gb-a1": (a, "0"), "gb-a2": (b, "0.1"), "gb-b1": (a, "0.1"), "gb-b2": (b, "0")}
        sims = [NodeProcess("sim", "--gearbox", g, "--connect", r, "--crack", crack, "--onset", "0.8",
                            "--duration", "1.5", "--speed", "max", "--seed", str(i))
                for i, (g, (r, crack)) in enumerate(plan.items())]
        assert [s.wait(60) for s in sims] == [0] * 4
        assert collector.wait_for(lambda c: all(len(c.of("feature", g)) == 16 for g in plan), 30), \
            {g: [f["window_index"] for f in collector.of("feature", g)] for g in plan}
    finally:
        codes = [m.stop() for m in monitors]
        collector.close()
        router_b.stop()
        router_a.stop()
    assert codes == [0, 0]
    assert not collector.errors, collector.errors[:3]
    owner = {}
    for g in plan:
        nodes = {s["node"] for s in collector.of("status", g) if s["role"] == "monitor"}
        assert len(nodes) == 1, f"{g} must be watched by exactly one monitor, got {nodes}"
        owner[g] = nodes.pop()
    assert owner["gb-a1"] == owner["gb-a2"] != owner["gb-b1"] == owner["gb-b2"]
    for g in ("gb-a2", "gb-b1"):  # the cracked ones raise an alarm after the onset
        assert any(x["transition"] == "raised" and x["window_start_s"] >= 0.8 for x in collector.of("alarm", g))
