"""Node settings: TOML file plus flag overrides, errors that name the field, zenoh config building."""

import json
import math

import pytest

from services.cli import build_parser
from services.errors import UsageError
from services.settings import MonitorNodeConfig, SimConfig, load
from services.settings.zenoh import zenoh_config


def _args(command, argv):
    parser, _ = build_parser(command)
    return parser.parse_args(argv)


def test_flags_override_file_and_file_overrides_defaults(tmp_path):
    path = tmp_path / "gearmon.toml"
    path.write_text('connect = ["tcp/10.0.0.1:7447"]\n[sim]\ngearbox = "gb7"\ncrack = 0.05\nseed = 3\n')
    config = load(SimConfig, _args("sim", ["--config", str(path), "--crack", "0.1"]), "sim")
    assert config.gearbox == "gb7" and config.seed == 3 and config.crack == 0.1
    assert config.connect == ["tcp/10.0.0.1:7447"]
    assert config.noise_var == 0.001 and config.chunk == 308 and config.speed == 1.0


def test_speed_max_is_infinite():
    assert math.isinf(load(SimConfig, _args("sim", ["--gearbox", "a", "--speed", "max"]), "sim").speed)
    assert load(SimConfig, _args("sim", ["--gearbox", "a", "--speed", "4"]), "sim").speed == 4.0


@pytest.mark.parametrize(
    "argv, field",
    [
        (["--gearbox", "gb 1"], "gearbox"),
        (["--gearbox", "gb1", "--crack", "1.5"], "crack"),
        (["--gearbox", "gb1", "--speed", "fast"], "speed"),
        (["--gearbox", "gb1", "--chunk", "0"], "chunk"),
    ],
)
def test_bad_flag_names_the_field_and_the_flag(argv, field):
    with pytest.raises(UsageError, match=rf"field '{field}' \(--{field}\)"):
        load(SimConfig, _args("sim", argv), "sim")


def test_bad_file_value_and_unknown_key_name_the_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[monitor]\nlearn = 1\ncolour = "red"\n')
    with pytest.raises(UsageError) as err:
        load(MonitorNodeConfig, _args("monitor", ["--config", str(path)]), "monitor")
    assert "field 'learn'" in str(err.value) and "field 'colour'" in str(err.value) and "bad.toml" in str(err.value)


def test_missing_config_file_is_a_usage_error(tmp_path):
    with pytest.raises(UsageError, match="no such file"):
        load(SimConfig, _args("sim", ["--config", str(tmp_path / "nope.toml")]), "sim")


def test_zenoh_config_mode_endpoints_and_scouting_off(tmp_path):
    config = zenoh_config(mode="client", connect=["tcp/127.0.0.1:1234"])
    assert json.loads(config.get_json("mode")) == "client"
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:1234"]
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    # A file that explicitly enables multicast scouting keeps it; the flags still set the endpoints.
    path = tmp_path / "z.json5"
    path.write_text('{ scouting: { multicast: { enabled: true } }, connect: { endpoints: ["tcp/10.1.1.1:7447"] } }')
    config = zenoh_config(mode="peer", listen=["tcp/127.0.0.1:0"], zenoh_config_file=path)
    assert json.loads(config.get_json("scouting/multicast/enabled")) is True
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/10.1.1.1:7447"]
    assert json.loads(config.get_json("mode")) == "peer"


def test_bad_zenoh_config_file_is_a_settings_error(tmp_path):
    path = tmp_path / "z.json5"
    path.write_text("{ mode: ")
    with pytest.raises(UsageError, match="zenoh_config"):
        load(SimConfig, _args("sim", ["--gearbox", "a", "--zenoh-config", str(path)]), "sim")


def test_every_stream_node_has_help():
    for command in ("router", "sim", "monitor", "alarms", "up"):
        parser, _ = build_parser(command)
        assert "--config" in parser.format_help() or command == "up"


def test_the_default_state_dir_does_not_depend_on_the_working_directory(tmp_path, monkeypatch):
    from pathlib import Path

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg"))
    assert MonitorNodeConfig().state_dir == tmp_path / "xdg" / "gearmon"
    for unset in ("", "relative/state"):  # the XDG rule: only an absolute XDG_STATE_HOME counts
        monkeypatch.setenv("XDG_STATE_HOME", unset)
        monkeypatch.setenv("HOME", str(tmp_path / "home"))
        assert MonitorNodeConfig().state_dir == tmp_path / "home" / ".local" / "state" / "gearmon"
    assert MonitorNodeConfig(state_dir=Path("here")).state_dir == Path("here")  # given: as given
    monkeypatch.setenv("XDG_STATE_HOME", str(tmp_path / "xdg"))
    help_text = "".join(build_parser("monitor")[0].format_help().split())  # argparse wraps at spaces and hyphens
    assert f"$XDG_STATE_HOME/gearmon,else~/.local/state/gearmon;here{tmp_path / 'xdg' / 'gearmon'}" in help_text
    assert not list(tmp_path.glob("state*"))
