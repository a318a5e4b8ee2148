"""The command-line side of the settings: the flags every node takes (--config, --log-level, the
Zenoh endpoints) and the help of a flag, its default read from the settings model.

Flags are declared with ``default=None`` so that "not given" is distinguishable from "given" (see
services.settings.load); the defaults live in the models, once.
"""

from __future__ import annotations

import argparse

from pydantic import BaseModel

from services.logs import DEFAULT_LEVEL, LEVELS
from services.settings.fields import DEFAULT_CONNECT, Fallback, shown


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    """--config, and --log-level (services.logs), which every node takes."""
    parser.add_argument(
        "--config", metavar="FILE.toml", default=None,
        help="settings file (top-level keys for every node, a [<command>] table for this one); flags override it",
    )
    add_log_level_argument(parser)


def add_log_level_argument(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--log-level", choices=LEVELS, default=None,
        help=f"the least severe lines shown on stderr, every line time-stamped (default: {DEFAULT_LEVEL}); "
        "debug and trace add Zenoh's own log (RUST_LOG, when set, decides Zenoh's instead)",
    )


def default_text(model: type[BaseModel], field: str) -> str | None:
    """The default of a setting as --help shows it: the field's Fallback if it has one (what
    applies when nothing sets it, in words), else the model's default; None when there is neither."""
    info = model.model_fields[field]
    fallback = next((m for m in info.metadata if isinstance(m, Fallback)), None)
    if fallback is not None:
        return fallback.text()
    default = info.get_default(call_default_factory=True)
    return None if default is None else shown(default)


def default_help(model: type[BaseModel], field: str, text: str) -> str:
    """Help text with the setting's default appended, so flags never repeat defaults by hand."""
    default = default_text(model, field)
    return text if default is None else f"{text} (default: {default})"


def add_session_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh flags every node takes. Defaults are None so a --config file can supply them."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--connect", action="append", metavar="ENDPOINT", default=None,
        help=f"endpoint of a router to connect to (repeatable; default {DEFAULT_CONNECT})",
    )
    group.add_argument(
        "--listen", action="append", metavar="ENDPOINT", default=None,
        help="also listen on ENDPOINT (repeatable); the node then runs as a peer that others can reach",
    )
    group.add_argument(
        "--zenoh-config", metavar="FILE.json5", default=None,
        help="zenoh configuration file passed through to zenoh (TLS, access control, endpoints); "
        "--connect/--listen override its endpoints",
    )
