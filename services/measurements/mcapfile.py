"""gearmon's own MCAP recordings as a measurement file: each recorded gearbox is a channel, named
by its gearbox id, with its recorded sample indices, rate and tach pulses.

Read with :class:`services.recording.reader.RecordingReader` (the streaming reader, so a recording cut
short yields what it holds). Gaps in a recorded stream stay gaps: its samples keep their indices.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from schemas import accel_chunk, keys
from schemas.messages import Tach
from services.measurements.base import Channel, MeasurementFile
from services.measurements.errors import MeasurementError


@dataclass
class McapFile(MeasurementFile):
    format: str = "gearmon recording"
    rates: dict[str, float] = field(default_factory=dict)

    @classmethod
    def open(cls, path) -> "McapFile":
        from schemas.recording import kind_of
        from services.recording.errors import RecordingError
        from services.recording.reader import RecordingReader

        self = cls(path)
        try:
            reader = RecordingReader(self.path)
            for message in reader.messages():
                if kind_of(message.topic) == "accel":
                    gearbox = keys.gearbox_of(message.topic)
                    if gearbox not in self.rates:
                        self.rates[gearbox] = accel_chunk.decode(message.data).sample_rate
                        self.channels.append(Channel(gearbox, len(self.channels)))
        except (RecordingError, accel_chunk.ChunkDecodeError) as exc:
            raise MeasurementError(self.path, str(exc)) from None
        if len(set(self.rates.values())) == 1:
            self.sample_rate, self.rate_source = next(iter(self.rates.values())), "its accel chunks"
        self.units = "m/s^2"
        return self

    def stream(self, channels: Sequence[Channel], size: int = 0, tach: Channel | None = None,
               tach_level: float | None = None, start: int = 0, end: int | None = None) -> Iterator["ChannelBlock"]:
        from services.measurements import ChannelBlock
        from schemas.recording import kind_of
        from services.recording.reader import RecordingReader

        by_name = {c.name: c for c in channels}
        pulses: dict[str, list[int]] = {c.name: [] for c in channels}
        for message in RecordingReader(self.path).messages():
            kind = kind_of(message.topic)
            if kind not in ("accel", "tach"):
                continue
            gearbox = keys.gearbox_of(message.topic)
            ch = by_name.get(gearbox)
            if ch is None:
                continue
            if kind == "tach":
                pulses[gearbox] += Tach.model_validate_json(message.data).pulse_indices
                continue
            try:
                chunk = accel_chunk.decode(message.data)
            except accel_chunk.ChunkDecodeError as exc:
                raise MeasurementError(self.path, f"undecodable accel chunk: {exc}", channel=gearbox) from None
            first, samples = chunk.first_index, chunk.samples
            lo, hi = max(start - first, 0), len(samples) if end is None else min(end - first, len(samples))
            if hi <= lo:
                continue
            mine = np.asarray([p for p in pulses[gearbox] if first + lo <= p < first + hi], dtype=np.int64)
            pulses[gearbox] = [p for p in pulses[gearbox] if p >= first + hi]
            yield ChannelBlock(ch, first + lo, samples[lo:hi].astype(np.float64), mine if len(mine) or tach else None)
