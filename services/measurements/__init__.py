"""Measurement files as sources: CSV (.csv, .csv.gz, .txt, .tsv), WAV, NumPy (.npy, .npz), MATLAB
(.mat v5/v7 and v7.3) and gearmon's own MCAP recordings, read through one interface.

>>> m = open_measurement("run.csv")                       # doctest: +SKIP
>>> rate = m.rate(given=20000.0)                          # checked against the file's own rate
>>> for block in m.stream(m.select(["acc1", 2])):         # each channel its own stream
...     block.channel.name, block.first_index, block.samples  # doctest: +SKIP

One module per format (``csvfile``, ``wavfile``, ``numpyfile``, ``matfile``, ``mcapfile``), the
shared behaviour in ``base`` (channels, rate checks, blocks, tach edges) and ``arrays`` (files of
named arrays); every problem is a :class:`MeasurementError` naming the file and the line or channel.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from services.measurements.base import BLOCK_SAMPLES, Block, Channel, MeasurementFile, id_part
from services.measurements.errors import MeasurementError

__all__ = ["Block", "Channel", "ChannelBlock", "MeasurementError", "MeasurementFile", "FORMATS",
           "open_measurement", "stream", "id_part"]

# File name ending -> the reader's module and class; the order is the one `--help` lists.
FORMATS: dict[str, tuple[str, str]] = {
    ".csv": ("csvfile", "CsvFile"), ".csv.gz": ("csvfile", "CsvFile"), ".txt": ("csvfile", "CsvFile"),
    ".tsv": ("csvfile", "CsvFile"), ".txt.gz": ("csvfile", "CsvFile"), ".tsv.gz": ("csvfile", "CsvFile"),
    ".wav": ("wavfile", "WavFile"),
    ".npy": ("numpyfile", "NpyFile"), ".npz": ("numpyfile", "NpzFile"),
    ".mat": ("matfile", "MatFile"),
    ".mcap": ("mcapfile", "McapFile"),
}


@dataclass(frozen=True)
class ChannelBlock:
    """Consecutive samples of one channel from sample ``first_index`` on; ``tach`` the absolute
    indices of the tach pulses among them (None: the file gives no tach)."""

    channel: Channel
    first_index: int
    samples: np.ndarray  # (n,) float64
    tach: np.ndarray | None = None


def format_of(path: Path) -> tuple[str, str] | None:
    name = path.name.lower()
    for ending in sorted(FORMATS, key=len, reverse=True):
        if name.endswith(ending):
            return FORMATS[ending]
    return None


def open_measurement(path: str | Path) -> MeasurementFile:
    """The measurement file at ``path``, its reader chosen by the file name's ending."""
    import importlib

    path = Path(path)
    kind = format_of(path)
    if kind is None:
        endings = " ".join(FORMATS)
        raise MeasurementError(path, f"unknown kind of file (known endings: {endings})")
    if not path.is_file():
        raise MeasurementError(path, "no such file" if not path.exists() else "not a file")
    module, cls = kind
    reader = getattr(importlib.import_module(f"services.measurements.{module}"), cls)
    return reader.open(path)


def stream(m: MeasurementFile, channels: Sequence[Channel], size: int = BLOCK_SAMPLES, tach: Channel | None = None,
           tach_level: float | None = None, start: int = 0, end: int | None = None) -> Iterator[ChannelBlock]:
    """Each selected channel's samples in [start, end) as its own stream of blocks, channel by
    channel within each block of the file (so the channels advance together)."""
    if hasattr(m, "stream"):
        yield from m.stream(channels, size, tach, tach_level, start, end)
        return
    for block in m.blocks(channels, size, tach, tach_level):
        first, n = block.first_index, len(block)
        lo, hi = max(start - first, 0), n if end is None else min(end - first, n)
        if end is not None and first >= end:
            break
        if hi <= lo:
            continue
        pulses = None
        if block.tach is not None:
            pulses = block.tach[(block.tach >= first + lo) & (block.tach < first + hi)]
        for j, ch in enumerate(channels):
            yield ChannelBlock(ch, first + lo, block.samples[lo:hi, j], pulses)
