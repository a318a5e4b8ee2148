"""Revolution tracking: the angle-domain revolutions of each window, each revolution used once.

The synchronous features average whole shaft revolutions (the TSA). A window of samples holds
revolutions that began in the window before it; :class:`RevolutionTracker` resamples each window
together with the previous one when the stream ran on without a gap, so that a revolution crossing
the boundary is not lost (at a speed where a window holds fewer than two revolutions, it may hold
no whole one), and gives each revolution to the window it ends in. With ``tsa_revolutions`` R the
TSA is over the last R revolutions, carried across windows.

:class:`ResidualVariance` is NA4's denominator: the running mean of the residual signal's variance
over the run's windows so far.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
from pydantic import BaseModel, ConfigDict

from diagnostics.synchronous import resample_revolutions
from diagnostics.windows import Window


class RevolutionsState(BaseModel):
    """The last R revolutions (for a TSA over them), the previous window (start, samples, pulses)
    and where the last revolution used started (None: none yet since the last break)."""

    model_config = ConfigDict(extra="forbid")

    revolutions: list[list[float]] = []
    previous: tuple[int, list[float], list[int]] | None = None
    last_revolution: float | None = None


class RevolutionTracker:
    """The revolutions of each window, resampled to ``points`` per revolution."""

    def __init__(self, points: int, tsa_revolutions: int | None = None):
        self.points = points
        self.tsa_revolutions = tsa_revolutions
        self._revolutions: deque[np.ndarray] = deque(maxlen=tsa_revolutions)
        self._previous: tuple[int, np.ndarray, np.ndarray] | None = None
        self._last_revolution = -math.inf

    def forget(self) -> None:
        """A window that is no measurement of the machine: no revolution of it, or across it, is used."""
        self._previous, self._last_revolution = None, -math.inf

    def revolutions(self, window: Window) -> np.ndarray:
        """The revolutions the TSA of ``window`` averages: those that end in it (a revolution
        counts as new when it starts more than half a revolution after the last one used), or with
        ``tsa_revolutions`` the last R up to them."""
        rows = self._window_revolutions(window)
        if self.tsa_revolutions is None:
            return rows
        self._revolutions.extend(rows)
        return np.array(self._revolutions).reshape(-1, self.points)

    def _window_revolutions(self, window: Window) -> np.ndarray:
        previous = self._previous
        if previous is not None and previous[0] + len(previous[1]) == window.start_sample:
            # Only the part of the previous window after the start of the last revolution used can
            # hold a revolution not yet used.
            used = self._last_revolution
            skip = 0 if math.isinf(used) else min(max(math.floor(used) + 1 - previous[0], 0), len(previous[1]))
            start, samples = previous[0] + skip, np.concatenate([previous[1][skip:], window.samples])
            pulses = np.union1d(previous[2], window.pulses)
        else:
            start, samples, pulses = window.start_sample, window.samples, window.pulses
            self._last_revolution = -math.inf
        self._previous = (window.start_sample, window.samples, window.pulses)
        rows, starts = resample_revolutions(samples, start, pulses, self.points)
        if len(rows) == 0:
            return rows
        new = starts > self._last_revolution + 0.5 * float(np.min(np.diff(np.unique(pulses))))
        rows, starts = rows[new], starts[new]
        if len(rows):
            self._last_revolution = float(starts[-1])
        return rows

    def state(self) -> RevolutionsState:
        previous = self._previous
        return RevolutionsState.model_construct(
            revolutions=[r.tolist() for r in self._revolutions],
            previous=None if previous is None else (previous[0], previous[1].tolist(), previous[2].tolist()),
            last_revolution=None if math.isinf(self._last_revolution) else self._last_revolution,
        )

    def restore(self, state: RevolutionsState) -> None:
        self._revolutions.clear()
        self._revolutions.extend(np.asarray(r, dtype=np.float64) for r in state.revolutions)
        if state.previous is not None:
            start, samples, pulses = state.previous
            self._previous = (int(start), np.asarray(samples, dtype=np.float64), np.asarray(pulses, dtype=np.int64))
        else:
            self._previous = None
        self._last_revolution = -math.inf if state.last_revolution is None else float(state.last_revolution)


class ResidualVariance:
    """The running mean of the residual signal's variance (NA4's denominator)."""

    def __init__(self, total: float = 0.0, count: int = 0):
        self.total, self.count = total, count

    def add(self, variance: float) -> None:
        if math.isfinite(variance):  # an overflowing window must not poison the run's average
            self.total += variance
            self.count += 1

    @property
    def mean(self) -> float:
        """The mean so far (NaN before the first window)."""
        return self.total / self.count if self.count else float("nan")

    def state(self) -> tuple[float, int]:
        return (self.total, self.count)
