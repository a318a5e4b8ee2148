"""Windower: chunked equals whole, gaps end the window and are reported, state round-trips."""

import json

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from diagnostics.windows import Gap, Window, Windower


def _chunks(n, sizes):
    """Split range(n) into consecutive chunks of the given sizes (cycled), the last one shorter."""
    bounds, position, i = [], 0, 0
    while position < n:
        step = sizes[i % len(sizes)]
        bounds.append((position, min(position + step, n)))
        position += step
        i += 1
    return bounds


def _push_chunked(w, x, sizes, first=0, pulses=None):
    events = []
    for a, b in _chunks(len(x), sizes):
        tach = None if pulses is None else pulses[(pulses >= first + a) & (pulses < first + b)]
        events += w.push(first + a, x[a:b], tach)
    return events


@given(
    sizes=st.lists(st.integers(1, 3000), min_size=1, max_size=8),
    size=st.integers(2, 700),
    n=st.integers(0, 5000),
)
def test_chunked_equals_whole(sizes, size, n):
    x = np.random.default_rng(n).standard_normal(n)
    pulses = np.arange(3, n, 137, dtype=np.int64)
    whole = Windower(size).push(100, x, pulses)
    chunked = _push_chunked(Windower(size), x, sizes, first=100, pulses=pulses)
    assert len(whole) == len(chunked) == n // size
    for a, b in zip(whole, chunked):
        assert (a.index, a.start_sample) == (b.index, b.start_sample)
        assert np.array_equal(a.samples, b.samples)
        assert np.array_equal(a.tach, b.tach) and np.array_equal(a.tach_before, b.tach_before)


def test_windows_tile_the_stream_and_carry_their_pulses():
    x = np.arange(10_000, dtype=np.float64)
    pulses = np.arange(0, 10_000, 1400, dtype=np.int64)
    windows = Windower(2800).push(0, x, pulses)
    assert [w.index for w in windows] == [0, 1, 2]
    for w in windows:
        assert np.array_equal(w.samples, np.arange(w.start_sample, w.end_sample))
        assert np.array_equal(w.tach, [w.start_sample, w.start_sample + 1400])
        expected_before = [] if w.index == 0 else [w.start_sample - 2800, w.start_sample - 1400]
        assert np.array_equal(w.tach_before, expected_before)


def test_forward_gap_drops_the_partial_window_and_restarts_at_the_new_index():
    w = Windower(100)
    assert w.push(0, np.zeros(150)) and w.pending == 50
    events = w.push(180, np.ones(120))
    assert events[0] == Gap(expected_index=150, got_index=180, dropped=50)
    assert isinstance(events[1], Window)
    assert events[1].index == 1 and events[1].start_sample == 180
    assert np.all(events[1].samples == 1.0)
    assert w.next_index == 300 and w.pending == 20


@pytest.mark.parametrize("got", [0, 120, 149])
def test_duplicate_overlap_or_backwards_index_is_a_gap_too(got):
    w = Windower(100)
    w.push(0, np.zeros(150))
    events = w.push(got, np.ones(100))
    assert events[0] == Gap(150, got, 50)
    assert events[1].start_sample == got and np.all(events[1].samples == 1.0)


def test_pulses_of_a_dropped_window_do_not_leak_into_the_next():
    w = Windower(100)
    w.push(0, np.zeros(50), np.array([10, 40]))
    (gap, window) = w.push(500, np.zeros(100), np.array([520]))
    assert isinstance(gap, Gap)
    assert np.array_equal(window.tach, [520])
    assert window.tach_before.size == 0  # pulses before a gap never steady the speed after it


def test_pulses_arriving_after_their_window_are_counted_not_used():
    w = Windower(100)
    w.push(0, np.zeros(150))
    (window,) = w.push(150, np.zeros(100), np.array([20, 120, 160, 230]))
    assert w.late_pulses == 1  # 20: its window [0, 100) is already out
    assert np.array_equal(window.tach, [120, 160])  # [100, 200)
    assert w.push(250, np.zeros(50))[0].tach.tolist() == [230]


def test_state_round_trips_through_json_and_continues_to_the_bit():
    rng = np.random.default_rng(1)
    x = rng.standard_normal(7000)
    pulses = np.arange(0, 7000, 1399, dtype=np.int64)
    reference = Windower(2800).push(5, x, pulses)
    w = Windower(2800)
    first = w.push(5, x[:4100], pulses[pulses < 4105])
    restored = Windower.from_state(json.loads(json.dumps(w.state())))
    rest = restored.push(4105, x[4100:], pulses[pulses >= 4105])
    for a, b in zip(reference, first + rest, strict=True):
        assert a.index == b.index and a.start_sample == b.start_sample
        assert np.array_equal(a.samples, b.samples) and np.array_equal(a.tach, b.tach)
        assert np.array_equal(a.tach_before, b.tach_before)


def test_from_revolutions_gives_the_papers_window():
    assert Windower.from_revolutions(2, 1400).size == 2800
    # Not a whole number of samples (a rate that is no multiple of the speed): the nearest sample.
    assert Windower.from_revolutions(1.5, 1399).size == 2099  # 2098.5 rounds up
    assert Windower.from_revolutions(2, 25_000 / 23.7).size == 2110  # 2109.70


@pytest.mark.parametrize("size", [0, 1, 2.5, True, "2800"])
def test_bad_size_is_refused_naming_the_parameter(size):
    with pytest.raises(ValueError, match="size"):
        Windower(size)


def test_two_dimensional_samples_are_refused():
    with pytest.raises(ValueError, match="one-dimensional"):
        Windower(10).push(0, np.zeros((3, 4)))
