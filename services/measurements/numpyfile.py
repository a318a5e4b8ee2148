"""NumPy files: ``.npy`` (one array: a vector is one channel, a matrix one channel per column, the
samples along its longer axis; read through a memory map) and ``.npz`` (named arrays, see
:mod:`services.measurements.arrays`; each is read whole when first used, as numpy loads them)."""

from __future__ import annotations

import zipfile
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from services.measurements.arrays import ArrayFile
from services.measurements.base import Channel, MeasurementFile, sample_position
from services.measurements.errors import MeasurementError


@dataclass
class NpyFile(MeasurementFile):
    format: str = ".npy file"
    array: np.ndarray | None = None
    transposed: bool = False

    @classmethod
    def open(cls, path) -> "NpyFile":
        self = cls(path)
        try:
            a = np.load(self.path, mmap_mode="r", allow_pickle=False)
        except OSError as exc:
            raise MeasurementError(self.path, f"cannot read: {exc.strerror or exc}") from None
        except ValueError as exc:  # a cut file, a bad header, pickled objects
            raise MeasurementError(self.path, f"not a readable .npy array ({exc})") from None
        if a.dtype.kind not in "fiu" or a.ndim not in (1, 2) or a.size == 0:
            raise MeasurementError(self.path, f"an array of {a.dtype} with shape {a.shape}: need a non-empty numeric vector or matrix")
        self.array = a
        if a.ndim == 1:
            self.channels, self.length = [Channel("ch0", 0)], a.shape[0]
        else:
            self.transposed = a.shape[1] > a.shape[0]
            k = min(a.shape)
            self.channels, self.length = [Channel(f"ch{j}", j) for j in range(k)], max(a.shape)
        return self

    def _read(self, columns: list[int], size: int) -> Iterator[tuple[np.ndarray, object]]:
        a = self.array
        for start in range(0, self.length, size):
            stop = min(start + size, self.length)
            # Copies (np.array), never views of the memory map: a block outlives the open file.
            if a.ndim == 1:
                rows = np.array(a[start:stop], dtype=np.float64)[:, None]
            elif self.transposed:
                rows = np.array(a[columns, start:stop], dtype=np.float64).T
            else:
                rows = np.array(a[start:stop][:, columns], dtype=np.float64)
            yield rows, sample_position(start)

    def close(self) -> None:
        self.array = None  # the memory map closes with its last reference


@dataclass
class NpzFile(ArrayFile):
    format: str = ".npz file"
    _zip: object = None

    @classmethod
    def open(cls, path) -> "NpzFile":
        self = cls(path)
        try:
            z = np.load(self.path, allow_pickle=False)
        except (OSError, zipfile.BadZipFile, ValueError, EOFError) as exc:
            raise MeasurementError(self.path, f"not a readable .npz archive ({exc})") from None
        self._zip = z
        try:
            self.add_arrays({name: z[name] for name in z.files})
        except (zipfile.BadZipFile, ValueError, EOFError, OSError) as exc:
            raise MeasurementError(self.path, f"a damaged .npz archive ({exc})") from None
        return self

    def close(self) -> None:
        if self._zip is not None:
            self._zip.close()
            self._zip = None
