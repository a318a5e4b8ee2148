"""Safe defaults, checked on the running processes: every gearmon node started with its default
settings listens on 127.0.0.1 only (the router) or on nothing at all (the clients), and binds no UDP
socket (multicast scouting is off).

The nodes run in a private network namespace so the router's default port 7447 cannot collide with
anything else on the machine; what they hold is read from /proc/<pid>/fd and /proc/<pid>/net.
"""

from __future__ import annotations

import json

import pytest

from services.settings import AlarmsConfig, MonitorNodeConfig, NodeConfig, RouterConfig, SimConfig
from test_reliability_harness import Listener, Node, connected_to, listeners, netns_available, wait_for
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

pytestmark = pytest.mark.skipif(not netns_available(), reason="needs permission to create network namespaces (root)")

SETTLE_S = 1.0  # after connecting, time to declare everything (a listener would be open by then)


def client_nodes(tmp_path) -> list[list[str]]:
    """Each client node with the fewest arguments it accepts (defaults for everything else)."""
    return [
        ["alarms"],
        ["record", "--out", str(tmp_path / "run.mcap")],
        ["sim", "--gearbox", "g1"],
        ["monitor", "--state-dir", str(tmp_path / "state")],
        ["view", "--headless", "--save", str(tmp_path / "view.rrd")],
    ]


def test_default_settings_listen_on_loopback_and_scout_nothing():
    router = json.loads(RouterConfig().zenoh().get_json("listen/endpoints"))
    assert router == ["tcp/127.0.0.1:7447"]
    for model, extra in [(NodeConfig, {}), (SimConfig, {"gearbox": "g1"}), (AlarmsConfig, {}),
                         (MonitorNodeConfig, {})]:
        cfg = model(**extra).zenoh()
        assert json.loads(cfg.get_json("mode")) == "client", model.__name__
        assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"], model.__name__
        assert json.loads(cfg.get_json("scouting/multicast/enabled")) is False, model.__name__


def test_running_nodes_listen_on_loopback_only(tmp_path):
    with Node(["router"], tmp_path, netns="new") as router:
        assert wait_for(lambda: Listener("tcp", "127.0.0.1", 7447) in listeners(router.pid), timeout=10), router.stderr()
        nodes = [Node(args, tmp_path, netns=router.pid).start() for args in client_nodes(tmp_path)]
        try:
            # Each node is up once it holds its link to the router (its signal handlers are set by then).
            for node in nodes:
                assert wait_for(lambda: connected_to(node.pid, 7447) or not node.alive(), 60), node.stderr()
            wait_for(lambda: False, timeout=SETTLE_S)
            for node in nodes:
                assert node.alive(), f"{node.name} died: {node.stderr()}"
                assert listeners(node.pid) == set(), f"{node.name} listens on {listeners(node.pid)}"
            assert listeners(router.pid) == {Listener("tcp", "127.0.0.1", 7447)}
        finally:
            codes = {node.name: node.stop() for node in nodes}
        assert all(code == 0 for code in codes.values()), codes


def test_up_listens_on_loopback_only(tmp_path):
    with Node(["up", "--duration", "20", "--out", str(tmp_path / "out"), "--no-view"], tmp_path, netns="new") as up:
        assert wait_for(lambda: bool(listeners(up.pid)), timeout=15), up.stderr()
        wait_for(lambda: False, timeout=SETTLE_S)
        assert up.alive(), up.stderr()
        assert listeners(up.pid) == {Listener("tcp", "127.0.0.1", 7447)}
