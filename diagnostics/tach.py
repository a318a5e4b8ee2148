"""The shaft speed a tach gives: one pulse per revolution, the speed from the pulses' spacing.

Pure and streaming: the tach arrives in blocks (each names the sample indices it covers and the
pulses in it); the speed is the sample rate over the median spacing of the block's pulses and of
the last pulse before them. A block that does not continue the previous one (a block lost on the
way) forgets that last pulse: the spacing across the hole would read as a revolution too long.

>>> speed = TachSpeed()
>>> speed.push(0, 3000, [0, 1400, 2800], 30800.0)
22.0
>>> speed.push(3000, 6000, [4200, 5600], 30800.0)  # spacings 1400 from 2800 on
22.0
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class TachSpeed:
    """The latest shaft speed (Hz) measured from tach blocks; None until two pulses are known."""

    def __init__(self) -> None:
        self.shaft_hz: float | None = None
        self._last_pulse: int | None = None
        self._next_block: int | None = None  # the start index the next contiguous block has

    def push(self, block_start: int, block_end: int, pulses: Sequence[int], sample_rate: float) -> float | None:
        """Add the block ``[block_start, block_end)`` with its pulse indices; return the speed."""
        if block_start != self._next_block:
            self._last_pulse = None  # a missing tach block would read as a revolution twice as long
        self._next_block = block_end
        known = ([self._last_pulse] if self._last_pulse is not None else []) + list(pulses)
        if len(known) >= 2:
            period = float(np.median(np.diff(known)))
            if period > 0:
                self.shaft_hz = sample_rate / period
        if pulses:
            self._last_pulse = pulses[-1]
        return self.shaft_hz
