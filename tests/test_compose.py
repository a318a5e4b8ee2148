"""compose.yaml (and deploy/compose.scale-out.yaml over it) and deploy/Dockerfile checked without a
Docker engine: structure, images, ports, volumes, every node's command parsed by the real `gearmon`
CLI, every gearbox monitored exactly once, the image holding every package and its volume folders
owned by its user; the zenoh config files it mounts load in zenoh."""

import re
from importlib.metadata import version
from pathlib import Path

import pytest
import yaml
import zenoh

from services.cli import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]
COMPOSE = yaml.safe_load((ROOT / "compose.yaml").read_text())
SERVICES = COMPOSE["services"]
GEARMON = {name: s for name, s in SERVICES.items() if s.get("image", "").startswith("gearmon")}
SCALE_OUT = yaml.safe_load((ROOT / "deploy" / "compose.scale-out.yaml").read_text())
DOCKERFILE = ROOT / "deploy" / "Dockerfile"


def merged(base: dict, override: dict) -> dict:
    """Compose's merge of an override file for what these tests read: a service's command
    replaced, its volumes merged by target, new services and volumes added."""
    out = {**base, "services": {k: dict(v) for k, v in base["services"].items()},
           "volumes": {**(base.get("volumes") or {}), **(override.get("volumes") or {})}}
    for name, service in override["services"].items():
        if name not in out["services"]:
            out["services"][name] = dict(service)
            continue
        target = out["services"][name]
        for key, value in service.items():
            if key == "volumes":
                by_target = {_mount(v)[1]: v for v in target.get("volumes", [])}
                by_target.update({_mount(v)[1]: v for v in value})
                target["volumes"] = list(by_target.values())
            else:
                target[key] = value
    return out


def _mount(volume) -> tuple[str, str, dict]:
    """(source, target, long form) of a short ("src:dst:ro") or long volume entry."""
    if isinstance(volume, dict):
        return volume["source"], volume["target"], volume
    source, target = volume.split(":")[:2]
    return source, target, {}


def _substitute(arg: str) -> str:
    """Compose's ${VAR:-default} interpolation, with the defaults (no environment)."""
    return re.sub(r"\$\{[A-Z_]+:-([^}]*)\}", r"\1", arg)


def test_router_is_the_official_zenoh_image_of_the_zenoh_version_we_use():
    router = SERVICES["router"]
    image, _, tag = router["image"].partition(":")
    assert image == "eclipse/zenoh"
    assert tag.split(".")[:2] == version("eclipse-zenoh").split(".")[:2]
    config_arg = router["command"][router["command"].index("-c") + 1]
    host_path = next(source for source, target, _ in map(_mount, router["volumes"]) if target == config_arg)
    config = zenoh.Config.from_file(str(ROOT / host_path))
    assert config.get_json("mode") == '"router"'
    assert config.get_json("scouting/multicast/enabled") == "false"


def test_only_the_router_publishes_ports_and_on_loopback_unless_configured():
    assert [name for name, s in SERVICES.items() if "ports" in s] == ["router"]
    assert [_substitute(p) for p in SERVICES["router"]["ports"]] == ["127.0.0.1:7447:7447"]
    assert "${GEARMON_ROUTER_PUBLISH:-" in SERVICES["router"]["ports"][0]


@pytest.mark.parametrize("compose", ["base", "scale-out"])
def test_no_host_file_is_mounted_so_that_a_missing_one_becomes_a_directory(compose):
    """A short-syntax bind of a host path that does not exist (certificates not made yet) is created
    by Docker as an empty directory; the long syntax with create_host_path false is an error."""
    document = COMPOSE if compose == "base" else SCALE_OUT
    for name, service in document["services"].items():
        for volume in service.get("volumes", []):
            source, target, long = _mount(volume)
            if source.startswith(("./", "/")):
                assert long.get("type") == "bind" and long.get("bind", {}).get("create_host_path") is False, (name, volume)
                assert long.get("read_only") is True, (name, volume)


@pytest.mark.parametrize("name", sorted(GEARMON))
def test_every_node_command_parses_with_the_cli(name):
    service = GEARMON[name]
    command = [_substitute(str(a)) for a in service["command"]]
    assert command[0] in COMMANDS, f"{name}: unknown gearmon command {command[0]!r}"
    parser, _ = build_parser(command[0])
    args = parser.parse_args(command[1:])
    assert str(args.zenoh_config) == "/deploy/client.json5", f"{name} must connect through the deployment config"
    assert service["depends_on"] == ["router"]


@pytest.mark.parametrize("name", sorted(GEARMON) + ["monitor-b"])
def test_node_volumes_exist_or_are_generated_certificates(name):
    services = merged(COMPOSE, SCALE_OUT)["services"]
    mounts = {target: source for source, target, _ in map(_mount, services[name]["volumes"])}
    assert {"/deploy/client.json5", "/certs/ca.pem", "/certs/node.pem", "/certs/node.key"} <= set(mounts)
    for target, source in mounts.items():
        if source.startswith("./deploy/certs/"):
            # Made by deploy/make_certs.py; the certificate's name is the node's role (= its ACL subject).
            assert Path(source).stem in {"ca", "router", "sim", "monitor", "record", "alarms", "view", "replay"}
        elif source.startswith("./"):
            assert (ROOT / source).exists(), f"{name}: {source} missing"
        else:
            assert source in merged(COMPOSE, SCALE_OUT)["volumes"], f"{name}: named volume {source} not declared"
    zenoh.Config.from_file(str(ROOT / "deploy" / "client.json5"))


@pytest.mark.parametrize("compose", ["base", "scale-out"])
def test_every_gearbox_is_monitored_exactly_once(compose):
    """Each simulated gearbox is watched by exactly one monitor or one monitor group (two would raise
    every alarm twice), with compose.yaml alone and with the scale-out file, whose monitors are one
    group sharing the gearboxes by themselves; a group's members all have the same pattern."""
    from schemas import keys

    services = (COMPOSE if compose == "base" else merged(COMPOSE, SCALE_OUT))["services"]
    monitors = {name: build_parser("monitor")[0].parse_args([_substitute(a) for a in s["command"][1:]])
                for name, s in services.items() if s.get("command", [None])[0] == "monitor"}
    watchers: dict[str, set[str]] = {}  # a monitor without a group, or a group: its patterns
    for name, args in monitors.items():
        watchers.setdefault(f"group {args.group}" if args.group else name, set()).add(args.gearbox)
    assert all(len(p) == 1 for p in watchers.values()), watchers
    gearboxes = [build_parser("sim")[0].parse_args(s["command"][1:]).gearbox
                 for s in services.values() if s.get("command", [None])[0] == "sim"]
    if compose == "base":
        assert len(monitors) == 1 and not any(a.group for a in monitors.values())
    else:
        assert len(watchers) == 1 and len(monitors) >= 2 and all(a.group for a in monitors.values()), monitors
    assert gearboxes
    for gearbox in gearboxes:
        key = zenoh.KeyExpr(keys.accel(gearbox))
        watching = [n for n, (p,) in watchers.items()
                    if zenoh.KeyExpr(keys.accel(keys.check_gearbox_pattern(p))).intersects(key)]
        assert len(watching) == 1, (gearbox, watching, watchers)


def _dockerfile() -> list[str]:
    """The Dockerfile's instructions, continuation lines joined."""
    text = re.sub(r"\\\n\s*", " ", DOCKERFILE.read_text())
    return [line.strip() for line in text.splitlines() if line.strip() and not line.lstrip().startswith("#")]


def test_the_image_holds_every_package_of_the_distribution():
    import tomllib

    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    copied = {line.split()[1] for line in _dockerfile() if line.startswith("COPY ")}
    for pattern in include:
        assert pattern.rstrip("*") in copied, f"{pattern} is in the distribution but not copied into the image"


def test_the_volume_folders_exist_in_the_image_owned_by_its_user():
    """Docker initialises a new named volume from the image's folder, ownership included; a folder
    the image lacks becomes a root-owned volume the node (uid 10001) cannot write."""
    lines = _dockerfile()
    user = next(line.split()[1] for line in lines if line.startswith("USER "))
    assert user in ("10001", "gearmon")
    run = " ".join(line for line in lines[:lines.index(f"USER {user}")] if line.startswith("RUN "))
    assert "--uid 10001" in run
    made = set(re.findall(r"mkdir -p ((?:/\S+\s*)+)", run)[0].split())
    owned = re.findall(r"chown (-R )?(10001|gearmon)\S* (\S+)", run)
    targets = {target for s in merged(COMPOSE, SCALE_OUT)["services"].values() if s.get("image", "").startswith("gearmon")
               for source, target, _ in map(_mount, s.get("volumes", [])) if not source.startswith(("./", "/"))}
    assert targets == {"/data/state", "/data/recordings"}
    for target in targets:
        assert target in made, f"{target} is not made in the image"
        assert any(target == path or (recursive and target.startswith(path.rstrip("/") + "/"))
                   for recursive, _, path in owned), f"{target} is not owned by uid 10001 in the image"


def test_gearmon_image_builds_from_files_that_exist():
    dockerfile = ROOT / next(iter(GEARMON.values()))["build"]["dockerfile"]
    assert dockerfile == DOCKERFILE
    for line in dockerfile.read_text().splitlines():
        if line.startswith("COPY "):
            for source in line.split()[1:-1]:
                assert (ROOT / source).exists(), f"{dockerfile.name}: COPY {source} missing"
    assert "ENTRYPOINT [\"gearmon\"]" in dockerfile.read_text()
