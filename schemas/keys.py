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
    gearmon/@group/<group>/member/<member>    liveliness token of a monitor group's member
    gearmon/@group/<group>/replica/<gearbox>  MonitorState (JSON): the owner's state, for its standby

``@group`` is a verbatim chunk: no wildcard matches it, so ``gearmon/**`` (a recorder, a viewer)
never receives a group's replicas; only a subscriber that names the group does.

``<gearbox>`` may be a pattern wherever a subscriber is declared: ``*`` (any gearbox), a zenoh chunk
pattern such as ``gb-$*``, or the shell-style ``gb-*`` (converted to ``gb-$*``).
"""

from __future__ import annotations

import re
from functools import lru_cache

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
_LONE_DOLLAR = re.compile(r"\$(?!\*)")  # zenoh allows '$' only in '$*'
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


def check_gearbox_pattern(pattern: str) -> str:
    """The one check of a gearbox pattern (a setting, a flag): ``pattern`` normalised to one zenoh
    key chunk (``gb-*`` becomes ``gb-$*``, ``**`` becomes ``*``); ValueError when it is none."""
    if not isinstance(pattern, str) or not _PATTERN.fullmatch(pattern) or _LONE_DOLLAR.search(pattern):
        raise ValueError(
            f"gearbox pattern {pattern!r} must be one key chunk: an id, '*', or an id with '*' wildcards"
        )
    # '$*' is zenoh's within-chunk wildcard; accept a bare '*' inside a chunk as the same thing, once
    # where several follow each other (zenoh refuses '$*$*'), and a chunk of nothing else as '*'.
    chunk = re.sub(r"(\$\*)+", "$*", re.sub(r"(?<!\$)\*", "$*", pattern))
    return "*" if chunk == "$*" else chunk


def gearbox_matches(pattern: str, gearbox: str) -> bool:
    """Whether the gearbox id ``gearbox`` is one that ``pattern`` (as check_gearbox_pattern takes it)
    selects: what a zenoh subscriber on ``gearmon/<pattern>/...`` receives of that gearbox, decided
    without zenoh (offline readers of a recording, a node choosing among the gearboxes it sees)."""
    return _pattern_regex(pattern).fullmatch(gearbox) is not None


@lru_cache(maxsize=256)
def _pattern_regex(pattern: str) -> re.Pattern:
    chunk = check_gearbox_pattern(pattern)
    if chunk == "*":
        return re.compile(r"[^/]+")
    return re.compile(".*".join(re.escape(part) for part in chunk.split("$*")), re.DOTALL)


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


GROUP_PREFIX = f"{ROOT}/@group"


def group_member(group: str, member: str = "*") -> str:
    return f"{GROUP_PREFIX}/{group}/member/{member}"


def group_replica(group: str, gearbox: str = "*") -> str:
    return f"{GROUP_PREFIX}/{group}/replica/{gearbox}"
