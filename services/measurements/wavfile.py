"""WAV files: PCM int16 / int32 (and 8- and 24-bit) or IEEE float32 / float64, one channel per WAV
channel (``ch0``, ``ch1``, ...), the rate from the file. Read through a memory map where scipy can
(every layout but 24-bit), so a long recording is never loaded whole. Integer samples are taken as
they are (ADC counts, units ``counts``); ``--scale`` turns them into physical units."""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.io import wavfile

from services.measurements.base import Channel, MeasurementFile, sample_position
from services.measurements.errors import MeasurementError


@dataclass
class WavFile(MeasurementFile):
    format: str = "WAV file"
    data: np.ndarray | None = None

    @classmethod
    def open(cls, path) -> "WavFile":
        self = cls(path)
        with warnings.catch_warnings():
            # scipy warns and returns what it has for a file cut short: that is an error here.
            warnings.simplefilter("error", wavfile.WavFileWarning)
            try:
                try:
                    rate, data = wavfile.read(self.path, mmap=True)
                except ValueError as exc:
                    if "mmap" not in str(exc):
                        raise
                    rate, data = wavfile.read(self.path)  # 24-bit: no memory map
            except OSError as exc:
                raise MeasurementError(self.path, f"cannot read: {exc.strerror or exc}") from None
            except (ValueError, wavfile.WavFileWarning, EOFError) as exc:
                raise MeasurementError(self.path, f"not a readable WAV file ({str(exc).splitlines()[0]})") from None
        if data.size == 0:
            raise MeasurementError(self.path, "no samples in the file")
        self.data = data if data.ndim == 2 else data[:, None]
        self.sample_rate, self.rate_source = float(rate), "its header"
        self.channels = [Channel(f"ch{j}", j) for j in range(self.data.shape[1])]
        self.length = self.data.shape[0]
        if data.dtype.kind in "iu":
            self.units = "counts"
        return self

    def _read(self, columns: list[int], size: int) -> Iterator[tuple[np.ndarray, object]]:
        d = self.data
        for start in range(0, self.length, size):
            # A copy (fancy indexing), never a view of the memory map.
            yield np.asarray(d[start:start + size, columns], dtype=np.float64), sample_position(start)

    def close(self) -> None:
        self.data = None
