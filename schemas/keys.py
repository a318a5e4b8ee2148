"""Zenoh key expressions of gearmon, defined once.

    gearmon/<gearbox>/accel          AccelChunk (binary, schemas/accel_chunk.md)
    gearmon/<gearbox>/tach           Tach (JSON)
    gearmon/<gearbox>/feature        FeatureSample (JSON)
    gearmon/<gearbox>/chart/<chart>  ChartPoint (JSON)
    gearmon/<gearbox>/alarm          Alarm (JSON)
    gearmon/<gearbox>/status         NodeStatus (JSON)
    gearmon/<gearbox>/state          queryable: MonitorState (JSON)
    gearmon/<gearbox>/source         queryable: Source (JSON), what produces the gearbox's data
    gearmon/node/<role>/<node>       liveliness token of a running node

``<gearbox>`` may be a pattern wherever a subscriber is declared: ``*`` (any gearbox), a zenoh chunk
pattern such as ``gb-$*``, or the shell-style ``gb-*`` (converted to ``gb-$*``).
"""

from __future__ import annotations

import re

ROOT = "gearmon"
NODE_PREFIX = f"{ROOT}/node"

# The one rule of a gearbox id: one key chunk of 1-64 letters, digits, '_', '.', '-'. Python code
# tests it with fullmatch only: re's '$' also matches before a trailing newline, so "gb1\n" would
# pass a '^...$' match (and then fail every pydantic model, whose regex engine is strict).
GEARBOX_ID_CHARS = r"[A-Za-z0-9_.\-]{1,64}"
# The same rule for JSON Schema and pydantic's `pattern` (ECMA-262 and Rust regex: '$' is the end of
# the text, no newline exception). Never used with Python's re.
GEARBOX_ID_PATTERN = f"^{GEARBOX_ID_CHARS}$"
_ID = re.compile(GEARBOX_ID_CHARS)
_PATTERN = re.compile(r"\*\*|\*|[A-Za-z0-9_.\-$*]{1,64}")
# Gearbox ids that would collide with the key space of the nodes themselves.
_RESERVED = {"node"}


def is_gearbox_id(gearbox: object) -> bool:
    """Whether ``gearbox`` is a valid gearbox id (see check_gearbox_id)."""
    return isinstance(gearbox, str) and _ID.fullmatch(gearbox) is not None and gearbox not in _RESERVED


def check_gearbox_id(gearbox: str) -> str:
    """Return ``gearbox`` if it is a valid gearbox id (one key chunk of [A-Za-z0-9_.-]), else raise ValueError."""
    if not is_gearbox_id(gearbox):
        raise ValueError(
            f"gearbox id {gearbox!r} must be 1-64 characters of letters, digits, '_', '.', '-' "
            f"and not one of {sorted(_RESERVED)}"
        )
    return gearbox


def gearbox_pattern(pattern: str) -> str:
    """Normalise a gearbox pattern to one zenoh key chunk: ``gb-*`` becomes ``gb-$*``."""
    if not isinstance(pattern, str) or not _PATTERN.fullmatch(pattern):
        raise ValueError(
            f"gearbox pattern {pattern!r} must be one key chunk: an id, '*', or an id with '*' wildcards"
        )
    if pattern in ("*", "**"):
        return "*"
    # '$*' is zenoh's within-chunk wildcard; accept a bare '*' inside a chunk as the same thing.
    return re.sub(r"(?<!\$)\*", "$*", pattern)


def accel(gearbox: str) -> str:
    return f"{ROOT}/{gearbox}/accel"


def tach(gearbox: str) -> str:
    return f"{ROOT}/{gearbox}/tach"


def feature(gearbox: str) -> str:
    return f"{ROOT}/{gearbox}/feature"


def chart(gearbox: str, chart_name: str = "*") -> str:
    return f"{ROOT}/{gearbox}/chart/{chart_name}"


def alarm(gearbox: str) -> str:
    return f"{ROOT}/{gearbox}/alarm"


def status(gearbox: str) -> str:
    return f"{ROOT}/{gearbox}/status"


def state(gearbox: str) -> str:
    return f"{ROOT}/{gearbox}/state"


def source(gearbox: str) -> str:
    return f"{ROOT}/{gearbox}/source"


def node_token(role: str, node: str) -> str:
    return f"{NODE_PREFIX}/{role}/{node}"


def _parts(key: str) -> list[str]:
    parts = str(key).split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise ValueError(f"not a gearmon key: {key!r}")
    return parts


def gearbox_of(key: str) -> str:
    """The gearbox id of a concrete gearmon key (``gearmon/<gearbox>/...``)."""
    return _parts(key)[1]


def topic_of(key: str) -> str:
    """The message kind of a concrete gearmon key: 'accel', 'tach', 'feature', 'chart', 'alarm', 'status', 'state', 'source'."""
    return _parts(key)[2]
