"""Security of a gearmon deployment with real zenoh sessions on 127.0.0.1.

Mutual TLS, user/password authentication and access control, each shown accepting what it should
and refusing what it should not. The shipped deploy/router.json5 and deploy/client.json5 are the
configurations under test (only endpoints and certificate paths are rewritten for the test
machine); the certificates come from deploy/make_certs.py, run as a subprocess like an operator would.
"""

from __future__ import annotations

import contextlib
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh
from test_reliability_harness import stop_leftover_nodes  # noqa: F401 - autouse: no node outlives its test

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy"
NODES = ["router", "sim", "replay", "monitor", "record", "alarms", "view", "edge-router"]
REFUSAL_TIMEOUT_MS = 1000


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_certs(out: Path, *names: str) -> Path:
    subprocess.run([sys.executable, str(DEPLOY / "make_certs.py"), str(out), *names], check=True, timeout=60)
    return out


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    return make_certs(tmp_path_factory.mktemp("certs"), *NODES)


@pytest.fixture(scope="module")
def rogue_certs(tmp_path_factory) -> Path:
    """A second, unrelated authority issuing a certificate with a trusted-looking name."""
    return make_certs(tmp_path_factory.mktemp("rogue"), "sim")


def config(base: Path | None, **overrides) -> zenoh.Config:
    """A zenoh config: the shipped file (if any), then ``a__b__c=value`` overrides of key a/b/c."""
    cfg = zenoh.Config.from_file(str(base)) if base is not None else zenoh.Config()
    for key, value in overrides.items():
        cfg.insert_json5(key.replace("__", "/"), json.dumps(value))
    return cfg


def router_config(certs: Path, port: int) -> zenoh.Config:
    return config(
        DEPLOY / "router.json5",
        listen__endpoints=[f"tls/127.0.0.1:{port}"],
        transport__link__tls__root_ca_certificate=str(certs / "ca.pem"),
        transport__link__tls__listen_certificate=str(certs / "router.pem"),
        transport__link__tls__listen_private_key=str(certs / "router.key"),
    )


def client_config(certs: Path, name: str | None, port: int, ca: Path | None = None, **extra) -> zenoh.Config:
    """deploy/client.json5 as node ``name`` (its certificate), or with no client certificate at all."""
    overrides = dict(
        connect__endpoints=[f"tls/127.0.0.1:{port}"],
        connect__timeout_ms=REFUSAL_TIMEOUT_MS,
        transport__link__tls__root_ca_certificate=str(ca or certs / "ca.pem"),
    )
    if name is None:
        overrides.update(
            transport__link__tls__enable_mtls=False,
            transport__link__tls__connect_certificate=None,
            transport__link__tls__connect_private_key=None,
        )
    else:
        overrides.update(
            transport__link__tls__connect_certificate=str(certs / f"{name}.pem"),
            transport__link__tls__connect_private_key=str(certs / f"{name}.key"),
        )
    overrides.update(extra)
    return config(DEPLOY / "client.json5", **overrides)


@contextlib.contextmanager
def deployment(certs: Path, *names: str):
    """A router from deploy/router.json5 and one mTLS client session per node name (``monitor#2``:
    a second session with the monitor's certificate)."""
    port = free_port()
    with contextlib.ExitStack() as stack:
        stack.enter_context(zenoh.open(router_config(certs, port)))
        yield {name: stack.enter_context(zenoh.open(client_config(certs, name.split("#")[0], port))) for name in names}


def wait_for(predicate, timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def matched(session: zenoh.Session, key: str) -> zenoh.Publisher:
    """A publisher on ``key`` once the router has told ``session`` that a subscriber matches it:
    what is put then is routed, whatever the machine's load (a fixed sleep is not enough under it)."""
    publisher = session.declare_publisher(key)
    assert wait_for(lambda: publisher.matching_status.matching, timeout=15), f"no subscriber matched {key}"
    return publisher


class Received:
    """Keys and payloads a subscriber got, in arrival order."""

    def __init__(self, session: zenoh.Session, key_expr: str):
        self.items: list[tuple[str, bytes]] = []
        self._sub = session.declare_subscriber(key_expr, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self.items.append((str(sample.key_expr), sample.payload.to_bytes()))

    def keys(self) -> list[str]:
        return [k for k, _ in self.items]

    def has(self, key: str, payload: bytes) -> bool:
        return (key, payload) in self.items


def refused(cfg: zenoh.Config) -> bool:
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError:
        return True
    session.close()
    return False


def test_make_certs_rejects_bad_names_with_one_line(tmp_path):
    result = subprocess.run(
        [sys.executable, str(DEPLOY / "make_certs.py"), str(tmp_path / "c"), "sim", "bad/name"],
        capture_output=True, text=True, timeout=60,
    )
    assert result.returncode == 2
    assert "bad/name" in result.stderr
    assert not (tmp_path / "c").exists(), "nothing is written when an argument is bad"


def test_private_keys_are_readable_by_owner_only(certs):
    for name in ["ca", *NODES]:
        assert (certs / f"{name}.key").stat().st_mode & 0o077 == 0, name


def test_mtls_router_accepts_a_certified_client_and_refuses_others(certs, rogue_certs):
    port = free_port()
    with zenoh.open(router_config(certs, port)) as router:
        with zenoh.open(client_config(certs, "sim", port)) as sim:
            assert list(sim.info.routers_zid()) == [router.info.zid()]
        # No client certificate at all: the router demands one.
        assert refused(client_config(certs, None, port))
        # A certificate with the right name from another authority.
        assert refused(client_config(rogue_certs, "sim", port, ca=certs / "ca.pem"))
        # A client that does not trust the router's authority refuses the router.
        assert refused(client_config(certs, "sim", port, ca=rogue_certs / "ca.pem"))
        # Plain TCP to a TLS listener.
        assert refused(config(None, mode="client", connect__endpoints=[f"tcp/127.0.0.1:{port}"],
                              connect__timeout_ms=REFUSAL_TIMEOUT_MS,
                              scouting__multicast__enabled=False))


def test_deploy_access_control_grants_each_role_only_its_keys(certs):
    with deployment(certs, "sim", "monitor", "record", "view") as nodes:
        sim, monitor, record, view = (nodes[n] for n in ("sim", "monitor", "record", "view"))
        # A separate observer: a session's own puts reach its own subscribers without the router.
        seen = Received(view, "gearmon/**")
        # Each sender knows the subscriber reached the router (on a key it may publish).
        allowed = {name: matched(session, key) for name, session, key in (
            ("sim", sim, "gearmon/g1/accel"), ("monitor", monitor, "gearmon/g1/alarm"),
            ("record", record, "gearmon/g1/status"))}
        # Denied first, then an allowed sentinel from the same session: per-session order is kept
        # through the router, so once the sentinel arrives a denied message would have too.
        sim.put("gearmon/g1/alarm", b"forged alarm")
        allowed["sim"].put(b"sim-ok")
        monitor.put("gearmon/g1/accel", b"forged samples")
        allowed["monitor"].put(b"monitor-ok")
        record.put("gearmon/g1/tach", b"forged tach")
        allowed["record"].put(b"record-ok")
        # No wait after the sentinels: a denied message would have come before its session's sentinel.
        assert wait_for(lambda: len(seen.items) >= 3)
        assert sorted(seen.items) == sorted([
            ("gearmon/g1/accel", b"sim-ok"),
            ("gearmon/g1/alarm", b"monitor-ok"),
            ("gearmon/g1/status", b"record-ok"),
        ])


def test_deploy_access_control_lets_the_monitor_serve_state_and_nodes_show_liveliness(certs):
    with deployment(certs, "sim", "monitor", "view") as nodes:
        sim, monitor, view = (nodes[n] for n in ("sim", "monitor", "view"))
        monitor.declare_queryable("gearmon/g1/state", lambda q: q.reply(q.key_expr, b'{"ok": true}'))
        sim.declare_queryable("gearmon/g2/state", lambda q: q.reply(q.key_expr, b'{"forged": true}'))
        alive = []
        # history: tokens declared before this subscriber reached the router are reported too.
        view.liveliness().declare_subscriber("gearmon/node/**", lambda s: alive.append(str(s.key_expr)), history=True)
        token = sim.liveliness().declare_token("gearmon/node/sim/sim-1")
        assert wait_for(lambda: "gearmon/node/sim/sim-1" in alive)
        # The token seen, the sim's queryable declared before it on the same session has reached
        # the router too (or was refused); the monitor's answers once its declaration has.
        replies = lambda: [r.ok.payload.to_bytes() for r in view.get("gearmon/*/state", timeout=2.0) if r.ok]  # noqa: E731
        assert wait_for(lambda: replies() != [], 15)
        assert replies() == [b'{"ok": true}']
        token.undeclare()


def test_deploy_access_control_lets_monitors_form_a_group_and_no_one_else(certs):
    """Members of a monitor group see each other's tokens and replicas; a simulator can neither
    forge a replica nor join, and the other nodes' 'gearmon/**' never carries a replica."""
    from schemas import keys

    with deployment(certs, "monitor", "monitor#2", "sim", "view") as nodes:
        a, b, sim, view = (nodes[n] for n in ("monitor", "monitor#2", "sim", "view"))
        members = []
        b.liveliness().declare_subscriber(keys.group_member("g"), lambda s: members.append(str(s.key_expr)),
                                          history=True)
        replicas = Received(b, keys.group_replica("g"))
        everything = Received(view, "gearmon/**")
        sim.liveliness().declare_token(keys.group_member("g", "sim-1"))
        token = a.liveliness().declare_token(keys.group_member("g", "monitor-1"))
        assert wait_for(lambda: keys.group_member("g", "monitor-1") in members, 15)
        sim.put(keys.group_replica("g", "g1"), b"forged state")
        # The sim's sentinel after it, on a key it may publish: once it arrives, so would have the forgery.
        matched(sim, "gearmon/g1/accel").put(b"sim-ok")
        matched(a, keys.group_replica("g", "g1")).put(b"state")
        assert wait_for(lambda: replicas.items and everything.items, 15)
        assert replicas.items == [(keys.group_replica("g", "g1"), b"state")]
        assert members == [keys.group_member("g", "monitor-1")], "the simulator's token is refused"
        assert everything.items == [("gearmon/g1/accel", b"sim-ok")], "no replica on gearmon/**"
        token.undeclare()


@pytest.fixture()
def usrpwd_router(tmp_path):
    """A router on plain TCP that authenticates by user/password and denies accel to the monitor."""
    dictionary = tmp_path / "users.txt"
    dictionary.write_text("sim:sim-secret\nmonitor:monitor-secret\n")
    dictionary.chmod(0o600)
    port = free_port()
    cfg = config(
        None,
        mode="router",
        listen__endpoints=[f"tcp/127.0.0.1:{port}"],
        scouting__multicast__enabled=False,
        transport__auth__usrpwd__dictionary_file=str(dictionary),
        access_control={
            "enabled": True,
            "default_permission": "allow",
            "rules": [{"id": "no-accel", "permission": "deny", "flows": ["ingress", "egress"],
                       "messages": ["put"], "key_exprs": ["gearmon/*/accel"]}],
            "subjects": [{"id": "monitors", "usernames": ["monitor"]}],
            "policies": [{"rules": ["no-accel"], "subjects": ["monitors"]}],
        },
    )
    with zenoh.open(cfg) as router:
        yield router, port


def usrpwd_client(port: int, user: str | None, password: str | None) -> zenoh.Config:
    overrides = dict(mode="client", connect__endpoints=[f"tcp/127.0.0.1:{port}"],
                     connect__timeout_ms=REFUSAL_TIMEOUT_MS, scouting__multicast__enabled=False)
    if user is not None:
        overrides.update(transport__auth__usrpwd__user=user, transport__auth__usrpwd__password=password)
    return config(None, **overrides)


def test_user_password_accepted_and_refused(usrpwd_router):
    router, port = usrpwd_router
    with zenoh.open(usrpwd_client(port, "sim", "sim-secret")) as sim:
        assert list(sim.info.routers_zid()) == [router.info.zid()]
    assert refused(usrpwd_client(port, "sim", "wrong"))
    assert refused(usrpwd_client(port, "intruder", "sim-secret"))
    assert refused(usrpwd_client(port, None, None))


def test_access_control_denies_a_key_to_a_subject(usrpwd_router):
    router, port = usrpwd_router
    seen = Received(router, "gearmon/**")
    with (
        zenoh.open(usrpwd_client(port, "sim", "sim-secret")) as sim,
        zenoh.open(usrpwd_client(port, "monitor", "monitor-secret")) as monitor,
    ):
        monitor.put("gearmon/g1/accel", b"denied")
        monitor.put("gearmon/g1/status", b"monitor-ok")
        sim.put("gearmon/g1/accel", b"sim-ok")
        # No wait after the sentinels: "denied" would have come before its session's "monitor-ok".
        assert wait_for(lambda: len(seen.items) >= 2)
        assert sorted(seen.items) == [("gearmon/g1/accel", b"sim-ok"), ("gearmon/g1/status", b"monitor-ok")]


def render_deploy(certs: Path, out: Path, port: int, node: str | None = None) -> Path:
    """The shipped router.json5 (or client.json5 as ``node``) with this machine's port and paths."""
    source = DEPLOY / ("router.json5" if node is None else "client.json5")
    text = (
        source.read_text()
        .replace('"tls/[::]:7447"', f'"tls/127.0.0.1:{port}"')
        .replace('"tls/router:7447"', f'"tls/127.0.0.1:{port}"')
        .replace("/certs/node.", f"{certs}/{node}.")
        .replace("/certs/", f"{certs}/")
    )
    path = out / f"{node or 'router'}.json5"
    path.write_text(text)
    return path


def test_gearmon_nodes_run_with_the_deploy_configs(certs, tmp_path):
    """`gearmon router` and `gearmon alarms` on the shipped files alone: the endpoints, certificates
    and access control all come from the files, as in compose.yaml."""
    from schemas.messages import Alarm
    from test_reliability_harness import Node

    port = free_port()
    alarm = Alarm(gearbox="g1", chart="ewma", feature="std", window_index=7, window_start_s=1.0,
                  window_end_s=1.1, statistic=2.0, cl=1.0, ucl=1.5, lcl=0.5, direction="above",
                  transition="raised", severity="alarm")
    with Node(["router", "--zenoh-config", str(render_deploy(certs, tmp_path, port))], tmp_path) as router:
        monitor_cfg = client_config(certs, "monitor", port)
        monitor_cfg.insert_json5("connect/timeout_ms", "10000")
        with zenoh.open(monitor_cfg) as monitor:
            printer = Node(["alarms", "--count", "1", "--duration", "20",
                            "--zenoh-config", str(render_deploy(certs, tmp_path, port, "alarms"))], tmp_path)
            with printer:
                # The printer is subscribed once the router tells the monitor someone matches the key.
                publisher = monitor.declare_publisher("gearmon/g1/alarm")
                assert wait_for(lambda: publisher.matching_status.matching, timeout=15), printer.stderr()
                publisher.put(alarm.model_dump_json())
                assert printer.wait(timeout=15) == 0, printer.stderr()
            assert Alarm.model_validate_json(printer.stdout().strip()) == alarm
        assert router.alive(), router.stderr()


def test_deploy_router_drops_a_message_over_its_size_limit_and_keeps_the_link(certs):
    limit = json.loads(zenoh.Config.from_file(str(DEPLOY / "router.json5")).get_json("transport/link/rx/max_message_size"))
    assert limit == 1 << 20
    with deployment(certs, "sim", "view") as nodes:
        seen = Received(nodes["view"], "gearmon/**")
        accel = matched(nodes["sim"], "gearmon/g1/accel")
        accel.put(b"x" * (2 * limit))
        accel.put(b"after")
        # No wait after "after": the oversized message, sent first on the same link, would be before it.
        assert wait_for(lambda: seen.items)
        assert seen.items == [("gearmon/g1/accel", b"after")]


def test_make_certs_adds_host_names_a_node_is_reached_under(tmp_path):
    """The central router of compose.yaml is reached as `central` by edge routers, which verify
    the name: its certificate must carry it."""
    from cryptography import x509

    make_certs(tmp_path, "router", "sim", "--also", "router=central,10.0.0.5")
    names = x509.load_pem_x509_certificate((tmp_path / "router.pem").read_bytes()).extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert set(names.get_values_for_type(x509.DNSName)) == {"localhost", "router", "central"}
    assert {str(a) for a in names.get_values_for_type(x509.IPAddress)} == {"127.0.0.1", "10.0.0.5"}
    sim = x509.load_pem_x509_certificate((tmp_path / "sim.pem").read_bytes()).extensions.get_extension_for_class(
        x509.SubjectAlternativeName).value
    assert "central" not in sim.get_values_for_type(x509.DNSName)
    bad = subprocess.run([sys.executable, str(DEPLOY / "make_certs.py"), str(tmp_path / "x"), "sim", "--also", "nobody=h"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--also" in bad.stderr and not (tmp_path / "x").exists()


def test_an_edge_router_chains_to_the_central_router_over_mtls(certs):
    """deploy/edge-router.json5 behind deploy/router.json5: a simulator on the edge reaches a viewer
    on the central router (the edge router's certificate is granted every role's rules)."""
    port, edge_port = free_port(), free_port()
    edge = config(
        DEPLOY / "edge-router.json5",
        connect__endpoints=[f"tls/127.0.0.1:{port}"],
        listen__endpoints=[f"tls/127.0.0.1:{edge_port}"],
        transport__link__tls__root_ca_certificate=str(certs / "ca.pem"),
        transport__link__tls__listen_certificate=str(certs / "edge-router.pem"),
        transport__link__tls__listen_private_key=str(certs / "edge-router.key"),
        transport__link__tls__connect_certificate=str(certs / "edge-router.pem"),
        transport__link__tls__connect_private_key=str(certs / "edge-router.key"),
    )
    with (
        zenoh.open(router_config(certs, port)),
        zenoh.open(edge),
        zenoh.open(client_config(certs, "view", port)) as view,
        zenoh.open(client_config(certs, "sim", edge_port)) as sim,
    ):
        seen = Received(view, "gearmon/**")
        publisher = sim.declare_publisher("gearmon/g1/accel")
        assert wait_for(lambda: publisher.matching_status.matching, 10)
        publisher.put(b"via the edge")
        assert wait_for(lambda: seen.items)
        assert seen.items == [("gearmon/g1/accel", b"via the edge")]
