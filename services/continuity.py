"""Sample-index continuity of an acceleration stream: where samples went missing, or came twice.

Every accel chunk carries the index of its first sample, so a receiver knows, chunk by chunk,
whether it got every sample: a chunk that starts past where the previous one ended is a gap (the
samples in between never arrived), one that starts before it an overlap (a repeated chunk, or the
sensor restarted). Used live by the recorder (a loss is reported the moment the next chunk shows
it) and afterwards by `gearmon inspect` on a recording.

After an overlap the stream is followed from the chunk that caused it, and a chunk that continues
where the stream ended before it is contiguous too: a repeated chunk, or one stray chunk far ahead
(a garbage index), does not make every later good chunk look like a gap.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Hole:
    """Samples ``expected`` .. ``got - 1`` never arrived."""

    expected: int
    got: int

    @property
    def missing(self) -> int:
        return self.got - self.expected


class IndexContinuity:
    """Follows one stream's chunks: :meth:`push` says whether each one left a hole before it."""

    def __init__(self, max_listed: int = 10):
        self.max_listed = max_listed
        self.end: int | None = None  # one past the last sample of the last chunk
        self._before: int | None = None  # where the stream ended before the last overlap or gap
        self.chunks = 0
        self.samples = 0
        self.gaps = 0
        self.missing_samples = 0
        self.overlaps = 0
        self.holes: list[Hole] = []  # the first max_listed of them

    def push(self, first_index: int, n_samples: int) -> Hole | None:
        """Account for one chunk; the hole before it, if samples are missing there."""
        self.chunks += 1
        self.samples += n_samples
        end, self.end = self.end, first_index + n_samples
        if end is None or first_index == end or first_index == self._before:
            self._before = None
            return None
        self._before = end
        if first_index < end:
            self.overlaps += 1
            return None
        hole = Hole(end, first_index)
        self.gaps += 1
        self.missing_samples += hole.missing
        if len(self.holes) < self.max_listed:
            self.holes.append(hole)
        return hole
