"""What a recorder does around the writer, with no Zenoh (the node shell is
services/nodes/record.py): :class:`Recorder` writes the received messages to one file or a
rotating series, each started with the recording's metadata; :class:`PhaseWatch` notices, in the
recorded status messages, when a monitor's state or a source's configuration is to be asked for
and stored. Clocks are passed in.
"""

from __future__ import annotations

import json
import time
from operator import itemgetter
from pathlib import Path
from typing import TYPE_CHECKING, Callable, Sequence

from schemas import keys
from schemas.messages import SOURCE_ROLES
from schemas.recording import kind_of, recording_record
from services import gearmon_version
from services.recording.writer import Received, RecordingWriter

if TYPE_CHECKING:
    from services.recording.losses import LossWatch
    from services.settings.record import RecordConfig


class Recorder:
    """Writes received messages to a (possibly rotating) recording. Single-threaded: the caller
    feeds it with :meth:`write` and :meth:`tick` from one loop; clocks are passed in.

    ``metadata`` gives the records each new file starts with; ``losses``, the account of what was
    missing in the streams received (kept for the end-of-recording summary)."""

    def __init__(self, config: RecordConfig, metadata: Callable[[], dict[str, dict[str, str]]] = dict,
                 losses: LossWatch | None = None):
        self.config = config
        self._metadata = metadata
        self._index = 0
        self.paths: list[Path] = []
        self.message_count = 0
        self.bytes_received = 0
        self._writer: RecordingWriter | None = None
        # The rotation thresholds, infinite when not rotating on that quantity.
        self._rotate_bytes = float("inf") if config.rotate_size is None else config.rotate_size * 1e6
        self._rotate_due = float("inf")  # monotonic time of the next rotation by time
        self.losses = losses

    def _path(self) -> Path:
        out = self.config.out
        if self.config.rotate_size is None and self.config.rotate_time is None:
            return out
        return out.with_name(f"{out.stem}-{self._index:04d}{out.suffix or '.mcap'}")

    def _open(self, now: float) -> RecordingWriter:
        path = self._path()
        self._index += 1
        writer = RecordingWriter(
            path,
            compression=self.config.compression,
            chunk_size=self.config.chunk_size,
            flush_interval=self.config.flush_interval,
            library=f"gearmon {gearmon_version()}",
        )
        self.paths.append(path)
        for name, data in self._metadata().items():
            writer.add_metadata(name, data)
        writer.flush()  # the header and metadata survive even an immediate kill
        self._writer = writer
        if self.config.rotate_time is not None:
            self._rotate_due = now + self.config.rotate_time
        return writer

    def writer(self, now: float) -> RecordingWriter:
        """The open file, a new one when a rotation is due."""
        writer = self._writer or self._open(now)
        if self._rotation_due(writer, now):
            writer.close()
            writer = self._open(now)
        return writer

    def _rotation_due(self, writer: RecordingWriter, now: float) -> bool:
        if now < self._rotate_due and writer.bytes_written < self._rotate_bytes:
            return False
        return writer.message_count > 0  # a file is never left without messages

    def write(self, item: Received, now: float) -> None:
        self.write_many((item,), now)

    def write_many(self, items: Sequence[Received], now: float) -> None:
        """Write received messages in order (RecordingWriter.write_received), rotating first when
        a rotation is due (checked again after every chunk closed on size)."""
        done = 0
        while done < len(items):
            done += self.writer(now).write_received(items, done)
        self.message_count += len(items)
        self.bytes_received += sum(map(len, map(itemgetter(1), items)))  # the payloads

    def add_metadata(self, records: dict[str, dict[str, str]]) -> None:
        if self._writer is not None:
            for name, data in records.items():
                self._writer.add_metadata(name, data)
            self._writer.flush()

    def tick(self, now: float) -> None:
        if self._writer is not None:
            self._writer.tick(now)

    def close(self, final_metadata: dict[str, dict[str, str]] | None = None) -> None:
        if self._writer is None:
            self._open(time.monotonic())
        assert self._writer is not None
        for name, data in (final_metadata or {}).items():
            self._writer.add_metadata(name, data)
        self._writer.close()


def recording_metadata(config: RecordConfig) -> dict[str, str]:
    """The gearmon.recording record of a file the recorder starts now with ``config``."""
    return recording_record(
        gearmon_version=gearmon_version(), keys=config.keys, compression=config.compression,
        chunk_size=config.chunk_size, flush_interval_s=config.flush_interval, started_unix_s=time.time(),
    )


class PhaseWatch:
    """Notices, from the recorded status messages, when a monitor's phase changes (it starts, or
    its baseline is learned) and when a source (a simulator) starts, so that the monitor's state or
    the source's configuration is asked for and stored at that moment too."""

    # At most this many queries a second: forged statuses that flip their state at every message
    # (seen in fuzzing) had the recorder query the monitors thousands of times a minute, which held
    # up the whole chain. What is skipped is asked when the file ends anyway.
    QUERIES_PER_S = 20

    def __init__(self, clock: Callable[[], float] = time.monotonic):
        self._phases: dict[str, str] = {}
        self._sources: dict[str, str] = {}  # gearbox -> node id of its source
        self._clock = clock
        self._recent: list[float] = []  # when the queries of the last second were asked
        self.skipped = 0

    def queries(self, item: Received) -> list[str]:
        """The keys to ask because of ``item``: gearmon/<gearbox>/state of a monitor that just
        changed phase, gearmon/<gearbox>/source of a simulator not heard from before."""
        if not item.key.endswith("/status") or kind_of(item.key) != "status":
            return []
        try:
            status = json.loads(item.payload)
            gearbox, role, state = keys.gearbox_of(item.key), status.get("role"), str(status.get("state"))
            node = str(status.get("node"))
        except (ValueError, AttributeError):
            return []
        if role == "monitor" and self._phases.get(gearbox) != state:
            self._phases[gearbox] = state
            return self._allowed(keys.state(gearbox))
        if role in SOURCE_ROLES and self._sources.get(gearbox) != node:
            self._sources[gearbox] = node
            return self._allowed(keys.source(gearbox))
        return []

    def _allowed(self, key: str) -> list[str]:
        now = self._clock()
        self._recent = [t for t in self._recent if now - t < 1.0]
        if len(self._recent) >= self.QUERIES_PER_S:
            self.skipped += 1
            return []
        self._recent.append(now)
        return [key]
