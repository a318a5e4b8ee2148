"""Rendezvous ownership of a monitor group (services.group.rendezvous): every member computes the
same owner, a join or a leave moves only the share of the member that came or went, and the shares
are balanced."""

import subprocess
import sys

from hypothesis import given
from hypothesis import strategies as st

from services.group import rendezvous

GEARBOXES = [f"gb-{i:04d}" for i in range(3000)]
MEMBERS = ["monitor-1a2b3c4d", "monitor-5e6f7a8b", "monitor-9c0d1e2f"]
ids = st.text("abcdefghijklmnopqrstuvwxyz0123456789-_.", min_size=1, max_size=20)


def test_the_weight_is_the_same_in_another_process():
    """Not Python's salted hash: another interpreter (another PYTHONHASHSEED) gets the same weights."""
    code = ("from services.group.rendezvous import weight; "
            "print([weight(m, g) for m in ['a', 'monitor-1'] for g in ['gb-1', 'x']])")
    here = [rendezvous.weight(m, g) for m in ["a", "monitor-1"] for g in ["gb-1", "x"]]
    for seed in ("1", "2"):
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                             env={"PYTHONHASHSEED": seed, "PYTHONPATH": "."})
        assert out.stdout.strip() == str(here)


@given(st.lists(ids, min_size=1, max_size=8, unique=True), ids)
def test_every_order_of_the_members_gives_the_same_ranking(members, gearbox):
    ranked = rendezvous.ranking(members, gearbox)
    assert sorted(ranked) == sorted(members)
    assert rendezvous.ranking(list(reversed(members)), gearbox) == ranked
    assert rendezvous.ranking(members + members[:1], gearbox) == ranked  # duplicates are one member
    assert rendezvous.owner(members, gearbox) == ranked[0]
    assert rendezvous.standby(members, gearbox) == (ranked[1] if len(ranked) > 1 else None)


def test_no_member_owns_nothing():
    assert rendezvous.owner([], "gb-1") is None and rendezvous.standby(["m"], "gb-1") is None
    assert rendezvous.shares([], GEARBOXES[:3]) == {}


def test_a_member_that_leaves_moves_only_its_own_gearboxes_to_their_standbys():
    before = {g: rendezvous.ranking(MEMBERS, g) for g in GEARBOXES}
    gone = MEMBERS[1]
    after = {g: rendezvous.owner([m for m in MEMBERS if m != gone], g) for g in GEARBOXES}
    moved = [g for g in GEARBOXES if after[g] != before[g][0]]
    assert all(before[g][0] == gone for g in moved)
    assert len(moved) == sum(before[g][0] == gone for g in GEARBOXES)
    assert all(after[g] == before[g][1] for g in moved), "the standby is the next owner"


def test_a_member_that_joins_takes_only_its_share_and_each_from_its_previous_owner():
    joined = "monitor-ffff0000"
    before = {g: rendezvous.owner(MEMBERS, g) for g in GEARBOXES}
    after = {g: rendezvous.ranking(MEMBERS + [joined], g) for g in GEARBOXES}
    moved = [g for g in GEARBOXES if after[g][0] != before[g]]
    assert all(after[g][0] == joined for g in moved), "only to the new member"
    assert all(after[g][1] == before[g] for g in moved), "the previous owner becomes its standby"
    # About a quarter: 3000 gearboxes, binomial p = 1/4, sd 24; 5 sd either side.
    assert 750 - 120 < len(moved) < 750 + 120, len(moved)


def test_the_shares_are_balanced():
    for n in (2, 3, 5):
        members = [f"monitor-{i:08x}" for i in range(n)]
        sizes = [len(s) for s in rendezvous.shares(members, GEARBOXES).values()]
        assert sum(sizes) == len(GEARBOXES) and len(sizes) == n
        expected = len(GEARBOXES) / n
        sd = (len(GEARBOXES) * (1 / n) * (1 - 1 / n)) ** 0.5
        assert all(abs(s - expected) < 5 * sd for s in sizes), (n, sizes)
