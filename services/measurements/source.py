"""A measurement file as the source of one or more gearbox streams: the options every command that
reads one shares (``analyze``, ``ingest``, ``baseline``), and the streams they make.

Gearbox ids: with one channel the stream is the gearbox ``--gearbox ID`` (default: the file's
stem, with each run of characters a key cannot hold turned into ``_``); with several, each channel
``<gearbox>.<channel>`` (the channel's name made key-safe the same way). Every id is checked as a
gearbox id (1-64 of letters, digits, ``_ . -``); two channels whose names give the same id are an
error.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from schemas import keys
from services.settings import FileSource
from services.measurements import BLOCK_SAMPLES, Channel, MeasurementError, MeasurementFile, id_part, open_measurement, stream


def file_source(args: argparse.Namespace, path: Path | None = None) -> FileSource:
    """The FileSource of parsed flags (``path``: one of several FILEs)."""
    fields = {k: getattr(args, k) for k in FileSource.model_fields if k != "file" and getattr(args, k, None) is not None}
    if getattr(args, "gearbox", None) is not None and "gearbox" not in fields:
        fields["gearbox"] = args.gearbox
    return FileSource(file=path if path is not None else args.file, **fields)


@dataclass
class OpenedSource:
    """A measurement file opened as gearbox streams: ``gearboxes`` maps each id to its channel."""

    config: FileSource
    measurement: MeasurementFile
    sample_rate: float
    gearboxes: dict[str, Channel]
    tach: Channel | None
    start_index: int
    end_index: int | None
    units: str

    @property
    def path(self) -> Path:
        return self.config.file

    def blocks(self, size: int = BLOCK_SAMPLES) -> Iterator[tuple[str, int, np.ndarray, np.ndarray | None]]:
        """(gearbox, first sample index, samples (scaled, float64), tach pulses or None)."""
        ids = {ch.name: g for g, ch in self.gearboxes.items()}
        scale = self.config.scale
        blocks = stream(self.measurement, list(self.gearboxes.values()), size, self.tach, self.config.tach_level,
                        self.start_index, self.end_index)
        seen = False
        for b in blocks:
            seen = True
            yield ids[b.channel.name], b.first_index, b.samples * scale if scale != 1.0 else b.samples, b.tach
        if not seen:
            raise MeasurementError(self.path, f"no samples between {self.config.start:g} s and "
                                   f"{'the end' if self.config.end is None else f'{self.config.end:g} s'}")

    def close(self) -> None:
        self.measurement.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def gearbox_ids(path: Path, base: str | None, channels: list[Channel]) -> dict[str, Channel]:
    """The gearbox id of each channel (the rule of this module's docstring)."""
    if base is None:
        stem = path.name
        for ending in (".gz",):
            stem = stem[: -len(ending)] if stem.lower().endswith(ending) else stem
        base = id_part(Path(stem).stem)[:64]
    try:
        keys.check_gearbox_id(base)
    except ValueError as exc:
        raise MeasurementError(path, f"--gearbox: {exc}") from None
    if len(channels) == 1:
        return {base: channels[0]}
    ids: dict[str, Channel] = {}
    for ch in channels:
        gearbox = f"{base}.{id_part(ch.name)}"
        try:
            keys.check_gearbox_id(gearbox)
        except ValueError as exc:
            raise MeasurementError(path, f"its gearbox id: {exc} (give a shorter --gearbox)", channel=ch.name) from None
        if gearbox in ids:
            raise MeasurementError(path, f"gives the gearbox id {gearbox!r} like channel {ids[gearbox].name!r}: "
                                   "choose one with --channel", channel=ch.name)
        ids[gearbox] = ch
    return ids


def open_source(config: FileSource) -> OpenedSource:
    """Open the file, choose its channels and rate, check the options against it."""
    m = open_measurement(config.file)
    try:
        rate = m.rate(config.sample_rate)
        tach = None if config.tach_channel is None else m.channel(config.tach_channel)
        chosen = m.select(config.channel)
        if tach is not None:
            if tach in chosen and config.channel:
                raise MeasurementError(m.path, "is both a --channel and the --tach-channel", channel=tach.name)
            chosen = [c for c in chosen if c != tach]
            if not chosen:
                raise MeasurementError(m.path, "no signal channel besides the tach")
        if config.tach_channel is not None and m.format == "gearmon recording":
            raise MeasurementError(m.path, "a recording carries its own tach: drop --tach-channel")
        gearboxes = gearbox_ids(m.path, config.gearbox, chosen)
        start = round(config.start * rate)
        end = None if config.end is None else round(config.end * rate)
        if end is not None and end <= start:
            raise MeasurementError(m.path, f"--end {config.end:g} s is not after --start {config.start:g} s")
        units = config.units or m.units
        if not units.isascii() or len(units.encode()) > 12:
            raise MeasurementError(m.path, f"--units {units!r}: at most 12 ASCII characters")
    except BaseException:
        m.close()
        raise
    return OpenedSource(config, m, rate, gearboxes, tach, start, end, units)
