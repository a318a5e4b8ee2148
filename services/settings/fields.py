"""The kinds of setting several nodes share, each checked in one place: a speed that may be 'max',
a gearbox id, a gearbox pattern, a detector preset file, a log level, a router endpoint; and
:class:`Fallback`, what a setting left unset comes to when something else fills it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

from pydantic import AfterValidator, BeforeValidator, Field

from schemas import keys
from services.logs import LEVELS

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"
"""Where a node finds its router, and where `gearmon router` and `gearmon up` listen, by default."""

LogLevel = Literal[LEVELS]
"""A --log-level: the stderr levels of services/logs.py, least verbose first."""


def _max_is_inf(value):
    return math.inf if isinstance(value, str) and value.strip().lower() == "max" else value


Speed = Annotated[float, BeforeValidator(_max_is_inf), Field(gt=0.0)]
"""A multiple of real time (or of a recording's pace); 'max' (any case) is inf: as fast as possible."""

# Not schemas.messages.GearboxId: its JSON Schema pattern would answer first, with a regex in the
# message; a setting's error says the rule in words (keys.check_gearbox_id).
GearboxIdSetting = Annotated[str, AfterValidator(keys.check_gearbox_id)]
"""One gearbox id (keys.check_gearbox_id)."""

GearboxPattern = Annotated[str, AfterValidator(keys.check_gearbox_pattern)]
"""A gearbox id or pattern (``gb-*``, ``*``), normalised to one zenoh key chunk."""


def _detector_loads(path: Path | None) -> Path | None:
    if path is not None:
        from schemas.detector import load_detector

        load_detector(path)  # ValueError with one line saying what is wrong with the file
    return path


DetectorFile = Annotated[Path | None, AfterValidator(_detector_loads)]
"""A detector preset file (schemas/json/detector.schema.json), read once when the settings are."""


@dataclass(frozen=True)
class Fallback:
    """What a setting comes to when nothing sets it, as --help shows it: for a default of None, what
    fills it (a detector preset, a baseline or the stream may first); for a default that depends on
    where the node runs, the rule. A text, or a callable returning the value (read from where that
    value is defined, so that help never repeats it by hand).

    Used as metadata: ``learn: Annotated[int | None, Fallback(...)] = Field(None, ...)``."""

    what: str | Callable[[], object]

    def text(self) -> str:
        return shown(self.what() if callable(self.what) else self.what)


def shown(value) -> str:
    """A default as --help writes it: lists space-separated ('none' if empty), None as 'none'."""
    if isinstance(value, (list, tuple)):
        return " ".join(map(str, value)) or "none"
    return "none" if value is None else str(value)
