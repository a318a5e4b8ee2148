"""Windows by sample count: cut a stream of samples, fed in chunks of any size, into fixed windows.

The paper (Section 4.2.1) cuts each 84 000-sample signal into 30 short-time signals of 2 800 samples,
two pinion revolutions at 22 Hz and 30.8 kHz ("0.09 s"). Windows are counted in samples, never in wall
clock, so a window is the same whatever the chunking of the stream or the arrival times.

The sample index is the authority on continuity. A chunk whose first index is not the next expected
index (a gap, an overlap, a duplicate or a backwards jump) ends the current window: its partial samples
are dropped and a :class:`Gap` is reported, and the next window starts at the chunk's first index.
Nothing is ever bridged or interpolated across a discontinuity.

Tach pulses (absolute sample indices of the start of each pinion revolution) may be pushed along with
the samples; each window carries the pulses that fall inside it, for the synchronous features.

>>> import numpy as np

from schemas.geometry import PAPER_WINDOW, window_samples
>>> w = Windower(size=4)
>>> [type(e).__name__ for e in w.push(0, np.arange(6.0))]
['Window']
>>> [type(e).__name__ for e in w.push(10, np.arange(4.0))]
['Gap', 'Window']
"""

from __future__ import annotations

from bisect import bisect_left
from dataclasses import dataclass, field

import numpy as np

from schemas.geometry import PAPER_WINDOW, window_samples

# The largest sample index there can be (sample indices and tach pulses are int64 on the wire).
INDEX_LIMIT = 2**63 - 1
# How far the sample index may jump and still be the same stream. Forward, up to MAX_GAP_SAMPLES
# (38.7 h at 30.8 kHz) it is data lost in a gap; backward, up to MAX_LATE_SAMPLES (68 s at 30.8 kHz)
# a late or duplicated chunk. Beyond either the index cannot be the continuation of the stream: the
# sensor (or something on its key) started a new stream there, which is taken as it comes rather
# than counted as lost data or refused as late for ever after (one chunk at 2**62 must not blind a
# gearbox). A jump back to 0 is a restart.
MAX_GAP_SAMPLES = 2**32
MAX_LATE_SAMPLES = 2**21


def discontinuity(expected: int, got: int) -> str:
    """What a chunk starting at ``got`` is when the stream was expected to go on at ``expected``:
    "none" (it goes on), "gap" (samples were lost), "late" (already past: a duplicate or a late
    chunk), "restart" (back to 0) or "jump" (a new stream, see MAX_GAP_SAMPLES).

    >>> [discontinuity(100, i) for i in (100, 400, 50, 0, 2**62)]
    ['none', 'gap', 'late', 'restart', 'jump']
    """
    if got == expected:
        return "none"
    if got > expected:
        return "gap" if got - expected <= MAX_GAP_SAMPLES else "jump"
    if got == 0:
        return "restart"
    return "late" if expected - got <= MAX_LATE_SAMPLES else "jump"


_NO_PULSES = np.zeros(0, dtype=np.int64)
_NO_PULSES.flags.writeable = False  # shared by every window without pulses


@dataclass(frozen=True, eq=False)
class Window:
    """One complete window: ``samples[i]`` is sample number ``start_sample + i``.

    ``index`` counts the windows emitted by one :class:`Windower` from 0 (it keeps counting across
    gaps). ``tach`` holds the absolute indices of the tach pulses with
    ``start_sample <= pulse < end_sample``; ``tach_before`` the last (up to two) pulses before the
    window when the stream ran without a gap into it, to steady the speed estimate at its start.
    """

    index: int
    start_sample: int
    samples: np.ndarray
    tach: np.ndarray = field(default_factory=lambda: _NO_PULSES)
    tach_before: np.ndarray = field(default_factory=lambda: _NO_PULSES)

    @property
    def pulses(self) -> np.ndarray:
        """``tach_before`` followed by ``tach``: every pulse known for this window, in order."""
        return np.concatenate([self.tach_before, self.tach])

    @property
    def end_sample(self) -> int:
        """One past the last sample of the window."""
        return self.start_sample + len(self.samples)


@dataclass(frozen=True)
class Gap:
    """A discontinuity in the sample index: ``got_index != expected_index``.

    ``got_index > expected_index`` is missing data; ``got_index < expected_index`` an overlap, a
    duplicate or a restart. ``dropped`` samples of the partial window were discarded.
    """

    expected_index: int
    got_index: int
    dropped: int = 0


class Windower:
    """Cut a sample stream into consecutive, non-overlapping windows of ``size`` samples.

    ``push(first_index, samples, tach_indices=None)`` returns the events the chunk completes, in
    order: a :class:`Gap` if the chunk does not continue the stream, then every :class:`Window` that
    the chunk completes. Pushing one long array, or the same array in chunks of any sizes, yields the
    same windows.
    """

    def __init__(self, size: int = PAPER_WINDOW):
        if isinstance(size, bool) or not isinstance(size, (int, np.integer)) or size < 2:
            raise ValueError(f"size must be an integer number of samples >= 2, got {size!r}")
        self.size = int(size)
        self._reset()

    @classmethod
    def from_revolutions(cls, revolutions: float, samples_per_rev: float) -> Windower:
        """A window of ``revolutions`` shaft revolutions of ``samples_per_rev`` samples each.

        At 22 Hz and 30 800 Hz a revolution is 1 400 samples, so ``from_revolutions(2, 1400)`` is the
        paper's 2 800-sample window. A product that is not a whole number of samples (a sample rate
        that is no integer multiple of the shaft speed) is rounded to the nearest sample.
        """
        if not revolutions > 0:
            raise ValueError(f"revolutions must be > 0, got {revolutions!r}")
        if not samples_per_rev > 0:
            raise ValueError(f"samples_per_rev must be > 0, got {samples_per_rev!r}")
        return cls(window_samples(revolutions, samples_per_rev, 1.0))

    def _reset(self) -> None:
        self._buffer = np.empty(self.size, dtype=np.float64)
        self._filled = 0
        self._start: int | None = None  # sample index of the current window's first sample
        self._pulses: list[int] = []  # sorted tach pulses; those from _next_pulse on are pending
        self._next_pulse = 0
        self._before: list[int] = []  # the last two pulses before it, while the stream is unbroken
        self._windows = 0
        self.late_pulses = 0  # pulses pushed after their window was complete (or before a gap)

    @property
    def next_index(self) -> int | None:
        """The sample index the stream is expected to continue with (None before the first push)."""
        return None if self._start is None else self._start + self._filled

    @property
    def windows(self) -> int:
        """Number of windows emitted so far."""
        return self._windows

    @property
    def pending(self) -> int:
        """Number of samples held in the current, partial window."""
        return self._filled

    def push(
        self, first_index: int, samples: np.ndarray, tach_indices: np.ndarray | None = None
    ) -> list[Window | Gap]:
        """Append the chunk ``samples`` whose first sample has index ``first_index``."""
        first_index = int(first_index)
        x = np.asarray(samples, dtype=np.float64)
        if x.ndim != 1:
            raise ValueError(f"samples must be one-dimensional, got shape {x.shape}")
        events: list[Window | Gap] = []
        expected = self.next_index
        if expected is None:
            self._start = first_index
        elif first_index != expected:
            events.append(Gap(expected, first_index, self._filled))
            self._start, self._filled = first_index, 0
            self._pulses, self._next_pulse, self._before = [], 0, []
        if tach_indices is not None:
            self._add_pulses(np.asarray(tach_indices), first_index, len(x))
        position = 0
        while position < len(x):
            if self._filled == 0 and len(x) - position >= self.size:
                # A whole window inside the chunk: one copy, straight from the chunk.
                events.append(self._emit(x[position : position + self.size].copy()))
                position += self.size
                continue
            take = min(self.size - self._filled, len(x) - position)
            self._buffer[self._filled : self._filled + take] = x[position : position + take]
            self._filled += take
            position += take
            if self._filled == self.size:
                events.append(self._emit(self._buffer.copy()))
        return events

    def _add_pulses(self, pulses: np.ndarray, first_index: int, n: int) -> None:
        if pulses.size == 0:
            return
        if pulses.ndim != 1 or not np.issubdtype(pulses.dtype, np.integer):
            raise ValueError("tach_indices must be a one-dimensional array of integer sample indices")
        window_start = self._start if self._start is not None else first_index
        # Pulses before the current window can no longer be used (counted); later ones wait for
        # their window.
        keep = pulses[pulses >= window_start]
        self.late_pulses += int(pulses.size - keep.size)
        if keep.size:
            pending = self._pulses[self._next_pulse :]
            self._pulses = np.union1d(pending, keep).astype(np.int64).tolist()
            self._next_pulse = 0

    def _emit(self, samples: np.ndarray) -> Window:
        start = self._start
        end = start + self.size
        # Pulses are consumed from a cursor, so a long stream pushed at once stays linear in time.
        k = bisect_left(self._pulses, end, lo=self._next_pulse)
        inside = self._pulses[self._next_pulse : k]
        self._next_pulse = k
        window = Window(
            self._windows,
            start,
            samples,
            np.array(inside, dtype=np.int64) if inside else _NO_PULSES,
            np.array(self._before, dtype=np.int64) if self._before else _NO_PULSES,
        )
        self._before = (self._before + inside)[-2:]
        self._windows += 1
        self._start, self._filled = end, 0
        return window

    def state(self) -> dict:
        """The complete state as JSON-ready plain data (floats round-trip exactly through JSON)."""
        return {
            "size": self.size,
            "start": self._start,
            "windows": self._windows,
            "late_pulses": self.late_pulses,
            "partial": self._buffer[: self._filled].tolist(),
            "pulses": self._pulses[self._next_pulse :],
            "before": list(self._before),
        }

    @classmethod
    def from_state(cls, state: dict) -> Windower:
        """Restore a windower saved with :meth:`state`; it continues exactly where it stopped."""
        w = cls(int(state["size"]))
        partial = np.asarray(state["partial"], dtype=np.float64)
        if len(partial) >= w.size:
            raise ValueError("state: the partial window is not shorter than the window size")
        w._start = None if state["start"] is None else int(state["start"])
        w._filled = len(partial)
        w._buffer[: w._filled] = partial
        w._windows = int(state["windows"])
        w.late_pulses = int(state.get("late_pulses", 0))
        w._pulses = [int(p) for p in state["pulses"]]
        w._before = [int(p) for p in state["before"]]
        return w
