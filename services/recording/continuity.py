"""Sample-index continuity of an acceleration stream: where samples went missing, or came twice.

Every accel chunk carries the index of its first sample, so a receiver knows, chunk by chunk,
whether it got every sample: a chunk that starts past where the previous one ended is a gap (the
samples in between never arrived), one that starts before it an overlap (a repeated chunk, or the
sensor restarted). Used live by the recorder (a loss is reported the moment the next chunk shows
it) and afterwards by `gearmon inspect` on a recording.

A chunk that starts before the stream's end (a repeated or stale chunk) is an overlap and leaves
the stream where it was, so that a stray chunk among good ones causes no false gap. When
RESYNC chunks in a row follow each other below the stream's end, they are the stream now (the
sensor restarted, or came back after one chunk with a garbage index far ahead): it is followed
from them on, without a gap, so that a single bad index cannot hide every later loss.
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

    RESYNC = 3  # chunks in a row below the stream's end that become the stream

    def __init__(self, max_listed: int = 10):
        self.max_listed = max_listed
        self.end: int | None = None  # one past the last sample of the stream so far
        self._below_end: int | None = None  # the run of chunks below it: where it ends ...
        self._below_run = 0  # ... and how many chunks long it is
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
        end = self.end
        if end is None or first_index == end:
            self.end, self._below_run = first_index + n_samples, 0
            return None
        if first_index < end:
            self.overlaps += 1
            if first_index == self._below_end:
                self._below_run += 1
            else:
                self._below_run = 1
            self._below_end = first_index + n_samples
            if self._below_run >= self.RESYNC:
                self.end, self._below_run = self._below_end, 0
            return None
        self.end, self._below_run = first_index + n_samples, 0
        hole = Hole(end, first_index)
        self.gaps += 1
        self.missing_samples += hole.missing
        if len(self.holes) < self.max_listed:
            self.holes.append(hole)
        return hole
