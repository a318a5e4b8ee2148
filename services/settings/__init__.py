"""Settings of every gearmon command, defined once: one pydantic model per node, read from
``--config FILE.toml`` with command-line flags overriding the file.

A TOML file may hold settings for several nodes: top-level keys apply to every node that has such a
field (e.g. ``connect``), a table named after the node (``[sim]``, ``[monitor]``, ...) to that node
only. Unknown keys are errors. Every validation error names the field and where its value came from.

A node's flags are declared beside its model (``add_sim_arguments`` next to SimConfig, ...) with
``default=None`` so that "not given" is distinguishable from "given"; the defaults live in the
models, once, and --help shows them from there (:func:`default_help`; a setting left None that
something else fills says what in its :class:`Fallback`).

    services/settings/fields.py    kinds of setting several nodes share (speed, gearbox id and
                                   pattern, detector file, log level), each checked once
    services/settings/flags.py     --config, --log-level, the Zenoh flags, a flag's help from its model
    services/settings/node.py      NodeConfig (Zenoh, log level), router, alarms, replay
    services/settings/source.py    the simulator, a measurement file's reading flags, `gearmon ingest`
    services/settings/realism.py   the simulator's realism options and their flags
    services/settings/monitor.py   the monitor (and what analyze shares with it)
    services/settings/up.py        `gearmon up`
    services/settings/view.py      `gearmon view`
    services/settings/record.py    `gearmon record` (not imported here: its defaults are the writer's, which loads mcap)
    services/settings/zenoh.py     a node's settings as a zenoh.Config; endpoint and key-expression checks
                                   (not imported here: it loads zenoh)

Importing this package loads no zenoh (a node's Zenoh config is built when asked for).
"""

from __future__ import annotations

import argparse
import importlib
import tomllib
from pathlib import Path
from typing import TypeVar

from pydantic import BaseModel, ValidationError

from services.errors import UsageError
from services.logs import DEFAULT_LEVEL, LEVELS, configure as configure_logs
from services.settings.flags import add_config_argument, add_log_level_argument, add_session_arguments, default_help, default_text
from services.settings.fields import (
    DEFAULT_CONNECT, DetectorFile, Fallback, GearboxIdSetting, GearboxPattern, LogLevel, Speed,
)
from services.settings.node import AlarmsConfig, NodeConfig, ReplayConfig, RouterConfig
from services.settings.realism import Realism, add_realism_arguments, realism_from_args
from services.settings.source import FileSource, IngestConfig, SimConfig
from services.settings.monitor import STREAM_RATE_HELP, MonitorNodeConfig, features_help, read_baseline, resolve_geometry
from services.settings.up import UpConfig
from services.settings.view import ViewConfig

Model = TypeVar("Model", bound=BaseModel)

# The commands that read a --config file: table name -> (module, settings model). A file's tables
# must be among them, and a top-level key must be a setting of at least one of them.
SECTIONS: dict[str, tuple[str, str]] = {
    "router": ("services.settings", "RouterConfig"),
    "sim": ("services.settings", "SimConfig"),
    "ingest": ("services.settings", "IngestConfig"),
    "monitor": ("services.settings", "MonitorNodeConfig"),
    "alarms": ("services.settings", "AlarmsConfig"),
    "up": ("services.settings", "UpConfig"),
    "record": ("services.settings.record", "RecordConfig"),
    "replay": ("services.settings", "ReplayConfig"),
    "view": ("services.settings", "ViewConfig"),
}


def section_model(section: str) -> type[BaseModel]:
    """The settings model of a --config table."""
    module, name = SECTIONS[section]
    return getattr(importlib.import_module(module), name)


def _setting_of_any_node(key: str) -> bool:
    return any(key in section_model(section).model_fields for section in SECTIONS)


def read_toml(path: str | Path, section: str, model: type[BaseModel]) -> dict:
    """The settings of ``section`` in a TOML file: shared top-level keys plus its own table.

    A table that names no configurable command, or a top-level key that is no node's setting, is
    an error (a typo would otherwise be silently ignored)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise UsageError(f"--config {path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"--config {path}: is a directory, not a TOML file") from None
    except UnicodeDecodeError:
        raise UsageError(f"--config {path}: not a text file (not UTF-8), not TOML") from None
    except OSError as exc:
        raise UsageError(f"--config {path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--config {path}: not valid TOML: {exc}") from None
    shared = {}
    for key, value in data.items():
        if key in SECTIONS:
            if not isinstance(value, dict):
                raise UsageError(f"--config {path}: [{key}] must be a table")
        elif key in model.model_fields or _setting_of_any_node(key):
            if key in model.model_fields:
                shared[key] = value
        elif isinstance(value, dict):
            raise UsageError(f"--config {path}: unknown table [{key}] (tables: {', '.join(f'[{s}]' for s in SECTIONS)})")
        else:
            raise UsageError(f"--config {path}: unknown key '{key}' (no node has such a setting)")
    return {**shared, **data.get(section, {})}


def load(model: type[Model], args: argparse.Namespace, section: str) -> Model:
    """Build ``model`` from the --config file (if any) then the flags that were given."""
    from_file = read_toml(args.config, section, model) if getattr(args, "config", None) else {}
    from_flags = {
        k: v for k, v in vars(args).items() if v is not None and k in model.model_fields
    }
    try:
        settings = model.model_validate({**from_file, **from_flags})
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            if not err["loc"]:  # a check across fields: its message says what is wrong
                problems.append(err["msg"].removeprefix("Value error, "))
                continue
            field = ".".join(str(p) for p in err["loc"])
            top = str(err["loc"][0]) if err["loc"] else ""
            source = f"--{top.replace('_', '-')}" if top in from_flags else (
                f"{args.config} [{section}]" if top in from_file else "settings"
            )
            problems.append(f"field '{field}' ({source}): {err['msg'].removeprefix('Value error, ')}")
        raise UsageError("; ".join(problems)) from None
    level = getattr(settings, "log_level", None)
    if level is not None:  # a node: its stderr time-stamped and filtered, Zenoh's log on
        configure_logs(level)
    return settings


__all__ = [
    "DEFAULT_CONNECT", "DEFAULT_LEVEL", "LEVELS", "SECTIONS", "STREAM_RATE_HELP", "AlarmsConfig", "DetectorFile",
    "Fallback", "FileSource", "GearboxIdSetting", "GearboxPattern", "IngestConfig", "LogLevel", "MonitorNodeConfig",
    "NodeConfig", "Realism", "ReplayConfig", "RouterConfig", "SimConfig", "Speed", "UpConfig", "ViewConfig",
    "add_config_argument", "add_session_arguments",
    "add_log_level_argument", "add_realism_arguments", "default_help", "default_text", "features_help", "load", "read_baseline",
    "read_toml", "realism_from_args", "resolve_geometry", "section_model",
]
