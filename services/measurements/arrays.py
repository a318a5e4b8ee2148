"""Files of named arrays (NumPy .npz, MATLAB .mat): each numeric vector of the common length is a
channel, named after its variable; a matrix adds one channel per column, ``<name>.<column>``.

A scalar named ``fs``, ``sample_rate``, ``Fs``, ``SampleRate``... carries the rate; a vector named
``t`` or ``time`` is a time vector, which gives the rate too and whose every step is checked. The
arrays are read by slices (a memory map, an HDF5 dataset, or an array already in memory), block by
block like every other format.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field

import numpy as np

from services.measurements.base import RATE_NAMES, Channel, MeasurementFile, sample_position
from services.measurements.errors import MeasurementError

_TIME = re.compile(r"^(t|time|times|time_s|timestamp)$", re.IGNORECASE)


@dataclass
class Column:
    """Where a channel's samples are: ``array[:, column]`` (``column`` None: a vector), with the
    samples along axis 0 (``transposed``: along axis 1)."""

    array: object
    column: int | None
    transposed: bool

    def read(self, start: int, stop: int) -> np.ndarray:
        a = self.array
        if self.column is None:
            return np.asarray(a[start:stop], dtype=np.float64).reshape(-1)
        part = a[self.column, start:stop] if self.transposed else a[start:stop, self.column]
        return np.asarray(part, dtype=np.float64).reshape(-1)


@dataclass
class ArrayFile(MeasurementFile):
    columns: list[Column] = field(default_factory=list)
    time: Column | None = None

    def add_arrays(self, arrays: Mapping[str, object]) -> None:
        """Take the channels, rate and time vector from ``arrays`` (name -> array-like with
        ``shape``, ``dtype`` and slicing)."""
        vectors: dict[str, tuple[object, int, bool]] = {}  # name -> (array, length, transposed)
        for name, a in arrays.items():
            shape = tuple(getattr(a, "shape", ()))
            kind = getattr(getattr(a, "dtype", None), "kind", "")
            if kind not in "fiub" or not kind:
                continue
            size = int(np.prod(shape)) if shape else 1
            if size == 1 and name.lower().replace(" ", "") in RATE_NAMES:
                rate = float(np.asarray(a[()] if shape == () else a[(0,) * len(shape)]))
                if not rate > 0:
                    raise MeasurementError(self.path, f"sample rate {rate!r} is not a positive number", channel=name)
                self.sample_rate, self.rate_source = rate, f"its variable {name!r}"
                continue
            if len(shape) == 1 or (len(shape) == 2 and min(shape) == 1):
                vectors[name] = (a, max(shape), len(shape) == 2 and shape[0] == 1)
            elif len(shape) == 2:
                vectors[name] = (a, max(shape), shape[1] > shape[0])
        if not vectors:
            raise MeasurementError(self.path, "no numeric vector or matrix in the file")
        length = max(n for _, n, _ in vectors.values())
        for name, (a, n, transposed) in vectors.items():
            if n != length or min(getattr(a, "shape")) == 0:
                continue
            shape = a.shape
            if _TIME.match(name) and self.time is None and (len(shape) == 1 or min(shape) == 1):
                self.time = Column(a, None if len(shape) == 1 else 0, transposed)
                continue
            if len(shape) == 1 or min(shape) == 1:
                col = None if len(shape) == 1 else 0
                self.channels.append(Channel(name, len(self.channels)))
                self.columns.append(Column(a, col, transposed))
            else:
                for j in range(min(shape)):
                    self.channels.append(Channel(f"{name}.{j}", len(self.channels)))
                    self.columns.append(Column(a, j, transposed))
        self.length = length
        if self.time is not None and self.sample_rate is None and length >= 2:
            head = self.time.read(0, min(length, 1000))
            period = (head[-1] - head[0]) / (len(head) - 1)
            if not period > 0:
                raise MeasurementError(self.path, "the time vector does not increase", channel="t")
            self.sample_rate, self.rate_source = 1.0 / period, "its time vector"

    def _read(self, columns: list[int], size: int) -> Iterator[tuple[np.ndarray, object]]:
        n = self.length or 0
        period = None if self.sample_rate is None else 1.0 / self.sample_rate
        last_t = None
        for start in range(0, n, size):
            stop = min(start + size, n)
            rows = np.column_stack([self.columns[c].read(start, stop) for c in columns])
            if self.time is not None and period is not None:
                t = self.time.read(start, stop)
                step = np.diff(t, prepend=t[0] - period if last_t is None else last_t)
                off = np.abs(step - period) > 0.5 * period
                if off.any():
                    i = int(np.argmax(off))
                    raise MeasurementError(self.path, f"sample {start + i}: the time vector steps {step[i]:.6g} s, "
                                           f"not one sample period ({period:.6g} s)")
                last_t = t[-1]
            yield rows, sample_position(start)
