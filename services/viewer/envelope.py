"""The min/max envelope of the raw trace: what the viewer plots instead of every sample.

Pure numpy. A plot of 30 800 samples a second per gearbox is an unreadable band and a large file;
the envelope keeps, per bucket of samples, their minimum and maximum, so the trace's range stays true.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Envelope:
    """Min/max of consecutive buckets of samples: ``start_index[k]`` is the first sample of bucket k."""

    start_index: np.ndarray  # int64
    low: np.ndarray  # float64
    high: np.ndarray  # float64

    def __len__(self) -> int:
        return int(self.start_index.size)


def _empty_envelope() -> Envelope:
    return Envelope(np.empty(0, np.int64), np.empty(0), np.empty(0))


def _concat(parts: list[Envelope]) -> Envelope:
    parts = [p for p in parts if len(p)]
    if not parts:
        return _empty_envelope()
    if len(parts) == 1:
        return parts[0]
    return Envelope(
        np.concatenate([p.start_index for p in parts]),
        np.concatenate([p.low for p in parts]),
        np.concatenate([p.high for p in parts]),
    )


class EnvelopeDecimator:
    """Streaming min/max envelope of a sampled signal, in buckets of ``bucket`` samples.

    Buckets are aligned to absolute sample indices (bucket k covers samples [k·bucket, (k+1)·bucket)),
    so the envelope does not depend on how the stream was chunked. A bucket left incomplete by a gap
    in the indices is emitted as it is (its range is still the true range of the samples it holds).
    Non-finite samples are ignored; a bucket with none finite has NaN bounds (a break in the plot).
    The envelope's overall min and max equal the raw signal's: the trace's range stays true.
    """

    def __init__(self, bucket: int) -> None:
        if int(bucket) != bucket or bucket < 1:
            raise ValueError(f"bucket must be an integer >= 1, got {bucket!r}")
        self.bucket = int(bucket)
        self._reset()

    def _reset(self) -> None:
        self._pending = np.empty(0)
        self._pending_start = 0  # sample index of _pending[0]

    @property
    def next_index(self) -> int:
        """Index of the sample that would continue the pending bucket."""
        return self._pending_start + self._pending.size

    def push(self, first_index: int, samples) -> Envelope:
        """Add samples starting at ``first_index``; return the buckets completed by them."""
        x = np.asarray(samples, dtype=np.float64).ravel()
        if first_index < 0:
            raise ValueError(f"first_index must be >= 0, got {first_index}")
        out: list[Envelope] = []
        if self._pending.size and first_index != self.next_index:
            out.append(self.flush())
        if not self._pending.size:
            self._pending_start = int(first_index)
        data = np.concatenate([self._pending, x]) if self._pending.size else x
        start = self._pending_start
        # Bucket boundaries at multiples of self.bucket, strictly inside (start, start + len(data)].
        b = self.bucket
        first_edge = (start // b + 1) * b
        edges = np.arange(first_edge, start + data.size + 1, b, dtype=np.int64)
        if edges.size:
            cut = int(edges[-1] - start)
            offsets = np.concatenate([[0], edges[:-1] - start]).astype(np.intp)
            out.append(_reduce(data[:cut], offsets, start))
            self._pending = data[cut:].copy()
            self._pending_start = int(edges[-1])
        else:
            self._pending = data.copy()
        return _concat(out)

    def flush(self) -> Envelope:
        """Emit the pending partial bucket (at a gap or the end of the stream)."""
        if not self._pending.size:
            return _empty_envelope()
        env = _reduce(self._pending, np.zeros(1, np.intp), self._pending_start)
        self._reset()
        return env


def _reduce(data: np.ndarray, offsets: np.ndarray, start: int) -> Envelope:
    # fmin/fmax skip NaN unless a whole bucket is NaN; +-inf are not samples either.
    clean = np.where(np.isfinite(data), data, np.nan)
    with np.errstate(invalid="ignore"):
        low = np.fmin.reduceat(clean, offsets)
        high = np.fmax.reduceat(clean, offsets)
    return Envelope(offsets.astype(np.int64) + start, low, high)
