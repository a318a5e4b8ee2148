"""Rendezvous (highest-random-weight) hashing: which member of a monitor group owns a gearbox.

Every member ranks the live members for a gearbox by a weight hashed from (member id, gearbox id)
and the highest wins; the second is its standby. Every member computes the same ranking from the
same set of member ids, with nothing exchanged but the set itself (liveliness tokens), and a member
that joins or leaves changes the owner only of the gearboxes it wins or held: about 1/N of them.

The hash is BLAKE2b, never Python's ``hash`` (salted per process: two members would disagree).

>>> owner(["m-a", "m-b", "m-c"], "gb-1") == owner(["m-c", "m-a", "m-b"], "gb-1")
True
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable


def weight(member: str, gearbox: str) -> int:
    """The weight of ``member`` for ``gearbox``: 64 bits of BLAKE2b over both ids (NUL-separated, so
    that no two pairs of ids make the same text)."""
    digest = hashlib.blake2b(f"{member}\0{gearbox}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "big")


def ranking(members: Iterable[str], gearbox: str) -> list[str]:
    """The members for ``gearbox``, best first: owner, standby, then the rest. Ties (as good as
    impossible in 64 bits) go to the larger member id, so that the order is total."""
    return sorted(set(members), key=lambda m: (weight(m, gearbox), m), reverse=True)


def owner(members: Iterable[str], gearbox: str) -> str | None:
    """The member that owns ``gearbox`` (None: no member)."""
    ranked = ranking(members, gearbox)
    return ranked[0] if ranked else None


def standby(members: Iterable[str], gearbox: str) -> str | None:
    """The member that takes ``gearbox`` over when its owner goes (None: fewer than two members)."""
    ranked = ranking(members, gearbox)
    return ranked[1] if len(ranked) > 1 else None


def shares(members: Iterable[str], gearboxes: Iterable[str]) -> dict[str, list[str]]:
    """member -> the gearboxes it owns (every member listed, an empty share included)."""
    members = sorted(set(members))
    out: dict[str, list[str]] = {m: [] for m in members}
    for gearbox in gearboxes:
        if members:
            out[ranking(members, gearbox)[0]].append(gearbox)
    return out
