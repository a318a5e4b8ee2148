"""What every reader of a measurement file gives: its channels, its rate, and sample blocks.

A :class:`MeasurementFile` is opened by :func:`services.measurements.open_measurement`; its
:meth:`~MeasurementFile.blocks` yields :class:`Block` s in time order, each holding consecutive
samples of every selected channel from one sample index, so that a long file is read in pieces
where the format allows (CSV and WAV line by line or through a memory map, ``.npy`` and MATLAB v7.3
by slices) and never held whole. Which channels, and the checks on the sample rate, are decided
once here for every format.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from services.measurements.errors import MeasurementError

# Samples per block read from a file: large enough that reading costs little per sample, small
# enough that a block of many channels stays a few megabytes.
BLOCK_SAMPLES = 65536
# How far a rate stated on the command line may be from the one a file's time column or header
# carries (relative): a time column printed with a few digits still gives the rate to far better.
RATE_TOLERANCE = 1e-3
# Names of the scalar that carries the sample rate in .npz and .mat files (case-insensitive).
RATE_NAMES = ("fs", "sample_rate", "samplerate", "sampling_rate", "sampling_frequency", "sr", "rate")


@dataclass(frozen=True)
class Channel:
    """One signal of the file: ``name`` (a column's header, a variable's name, or ``ch<index>``)
    and ``index``, its position among the file's channels, counted from 0."""

    name: str
    index: int


@dataclass(frozen=True)
class Block:
    """Consecutive samples of the selected channels: ``samples[:, j]`` is channel j's, from sample
    ``first_index`` on. ``tach``, when the file has a tach channel, holds the absolute sample
    indices of the tach pulses (one per revolution) among these samples."""

    first_index: int
    samples: np.ndarray  # (n, channels) float64
    tach: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.samples)


@dataclass
class MeasurementFile:
    """A measurement file opened for reading. Subclasses set ``channels`` and ``sample_rate`` and
    implement :meth:`_read` (every channel's samples in order, in blocks)."""

    path: Path
    channels: list[Channel] = field(default_factory=list)
    sample_rate: float | None = None  # what the file itself says (None: it does not say)
    units: str = "m/s^2"
    rate_source: str = ""  # where the file's rate comes from, for messages ("its time column")
    length: int | None = None  # samples per channel, where known before reading

    format: str = ""
    _done: int = 0  # samples read so far

    # -- channels -------------------------------------------------------------------------------

    def channel(self, wanted: str | int) -> Channel:
        """The channel named ``wanted``, or at index ``wanted`` (an int, or a string of digits that
        is no channel's name)."""
        if isinstance(wanted, str):
            for ch in self.channels:
                if ch.name == wanted:
                    return ch
            if not wanted.lstrip("-").isdigit():
                names = ", ".join(c.name for c in self.channels) or "none"
                raise MeasurementError(self.path, f"no such channel (the file has: {names})", channel=wanted)
            wanted = int(wanted)
        if not 0 <= wanted < len(self.channels):
            raise MeasurementError(
                self.path, f"no channel at index {wanted}: the file has {len(self.channels)} (0..{len(self.channels) - 1})"
            )
        return self.channels[wanted]

    def select(self, wanted: Sequence[str | int] | None) -> list[Channel]:
        """The channels asked for (each once), or every channel when none is asked for."""
        if not wanted:
            if not self.channels:
                raise MeasurementError(self.path, "no signal channel in the file")
            return list(self.channels)
        chosen: list[Channel] = []
        for w in wanted:
            ch = self.channel(w)
            if ch in chosen:
                raise MeasurementError(self.path, "asked for twice", channel=ch.name)
            chosen.append(ch)
        return chosen

    # -- rate -----------------------------------------------------------------------------------

    def rate(self, given: float | None) -> float:
        """The sample rate to use: the file's, checked against ``given`` when both exist."""
        if given is not None and not (math.isfinite(given) and given > 0):
            raise MeasurementError(self.path, f"--sample-rate must be a positive number of Hz, got {given!r}")
        own = self.sample_rate
        if own is None:
            if given is None:
                raise MeasurementError(self.path, f"the {self.format or 'file'} does not carry its sample rate: give --sample-rate HZ")
            return float(given)
        if given is not None and abs(given - own) > RATE_TOLERANCE * own:
            raise MeasurementError(
                self.path, f"--sample-rate {given:g} Hz contradicts {self.rate_source or 'the file'} ({own:.6g} Hz)"
            )
        return float(given) if given is not None else float(own)

    # -- samples --------------------------------------------------------------------------------

    def blocks(self, channels: Sequence[Channel], size: int = BLOCK_SAMPLES, tach: Channel | None = None,
               tach_level: float | None = None) -> Iterator[Block]:
        """The selected channels' samples in blocks of up to ``size`` samples, in time order.

        Every block is checked: a non-finite sample is a :class:`MeasurementError` naming the
        channel and where it is. With ``tach`` (a pulse-train channel of the file), each block
        carries the pulses found in it (rising edges through ``tach_level``, by default halfway
        between the lowest and highest value of the first block).
        """
        columns = [c.index for c in channels] + ([tach.index] if tach is not None else [])
        edges = None if tach is None else TachEdges(tach_level)
        first = 0
        try:
            for data, where in self._read(columns, size):
                first += data.shape[0]
                self._done = first
                yield from self._checked(data, where, channels, first - data.shape[0], edges)
        except OSError as exc:  # a file cut short under a memory map or an HDF5 dataset
            raise MeasurementError(self.path, f"unreadable after sample {first} ({exc})") from None
        if first == 0:
            raise MeasurementError(self.path, "no samples in the file")

    def _checked(self, data, where, channels, first, edges) -> Iterator[Block]:
        """The block of rows ``data`` (the signal columns, then the tach column if any), checked."""
        if data.shape[0] == 0:
            return
        signal = data[:, : len(channels)]
        bad = ~np.isfinite(signal)
        if bad.any():
            row, col = np.argwhere(bad)[0]
            raise MeasurementError(self.path, f"{where(int(row))}: channel {channels[col].name!r}: "
                                   f"not a finite number ({float(signal[row, col])!r})")
        yield Block(first, signal, None if edges is None else edges.push(first, data[:, -1]))

    def _read(self, columns: list[int], size: int) -> Iterator[tuple[np.ndarray, object]]:
        """(rows, where) per block: ``rows`` (n, len(columns)) float64 of the file's ``columns``;
        ``where(row)`` names row ``row`` of the block for a message ("line 1203", "sample 5000")."""
        raise NotImplementedError

    def progress(self) -> float | None:
        """How much of the file the reading has passed, 0 to 1 (None: not known)."""
        if not self.length:
            return None
        return min(self._done / self.length, 1.0)

    def close(self) -> None:
        """Release the file (a reader holding a memory map or an open file overrides this)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def sample_position(first: int):
    """``where`` for formats addressed by sample: 'sample N' (counted from 0)."""
    return lambda row: f"sample {first + row}"


class TachEdges:
    """Tach pulses from a pulse-train channel: the sample of each rising edge through ``level``.

    Stateful across blocks, so a pulse on a block boundary is found once and the edges are the same
    whatever the block size. Without ``level``, halfway between the extremes of the first block.
    """

    def __init__(self, level: float | None = None):
        self.level = level
        self._high: bool | None = None

    def push(self, first_index: int, values: np.ndarray) -> np.ndarray:
        if self.level is None:
            self.level = 0.5 * (float(np.nanmin(values)) + float(np.nanmax(values)))
        high = values > self.level
        before = np.concatenate([[high[0] if self._high is None else self._high], high[:-1]])
        self._high = bool(high[-1])
        return first_index + np.flatnonzero(high & ~before).astype(np.int64)


_INVALID_ID = re.compile(r"[^A-Za-z0-9_.\-]+")


def id_part(text: str) -> str:
    """``text`` as part of a gearbox id: each run of characters a key may not hold becomes '_'."""
    part = _INVALID_ID.sub("_", text.strip()).strip("_")
    return part or "_"
