"""Writing a gearmon recording: :class:`RecordingWriter`, the one writer the recorder and
`recover` share (the format is schemas/recording.py).

Chunks are closed on size and on a time bound, so a recorder killed with SIGKILL loses at most the
last ``flush_interval`` seconds: every completed chunk is readable with the streaming reader
(:class:`services.recording.reader.RecordingReader`), and `gearmon recover` rewrites such a file
into an indexed one.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO, NamedTuple, Sequence

from mcap.writer import CompressionType, Writer

from schemas.recording import (
    PROFILE,
    SENSOR_TIME_NS,
    ChannelSpec,
    channel_spec_for,
    kind_of,
    repeated_name,
    sensor_time_ns,
)
from services.recording.chunk_buffer import ChunkBuffer, Lane
from services.recording.errors import RecordingError

# Measured in bench/record.py (docs/benchmarks.md, ## recording): float32 acceleration barely
# compresses (zstd ~1.09x, lz4 1.00x) while compression costs most of the write throughput.
DEFAULT_COMPRESSION = "none"
COMPRESSIONS: dict[str, CompressionType] = {
    "none": CompressionType.NONE,
    "lz4": CompressionType.LZ4,
    "zstd": CompressionType.ZSTD,
}
DEFAULT_CHUNK_SIZE = 1024 * 1024
DEFAULT_FLUSH_INTERVAL = 1.0  # s: the most a SIGKILL may lose


class Received(NamedTuple):
    """One message as the recorder received it: its key, payload, Zenoh encoding and receive time
    (log time, ns since the Unix epoch)."""

    key: str
    payload: bytes
    encoding: str
    log_time: int


class RecordingWriter:
    """One MCAP file being written: channels registered on first use, chunks closed on size
    (``chunk_size`` bytes) and on time (``flush_interval`` seconds since the last flush, checked
    by :meth:`tick` with the caller's clock).

    The file object is passed in (or opened from a path); :meth:`close` writes the summary and
    index and closes a file it opened. The mcap ``Writer`` writes the file's structure; messages go
    into its chunk through a :class:`ChunkBuffer` (``packed=False``: through the writer's own
    ``add_message``, the same bytes, several times slower).
    """

    def __init__(
        self,
        output: str | Path | IO[bytes],
        *,
        compression: str = DEFAULT_COMPRESSION,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval: float = DEFAULT_FLUSH_INTERVAL,
        library: str = "gearmon",
        packed: bool = True,
    ):
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {sorted(COMPRESSIONS)}, got {compression!r}")
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be > 0 bytes, got {chunk_size}")
        if not flush_interval > 0:
            raise ValueError(f"flush_interval must be > 0 s, got {flush_interval}")
        self.compression = compression
        self.chunk_size = chunk_size
        self.flush_interval = flush_interval
        self._owns = not hasattr(output, "write")
        if self._owns:
            try:
                self._stream: IO[bytes] = open(output, "wb")
            except OSError as exc:
                raise RecordingError(f"cannot write {output}: {exc.strerror or exc}") from exc
        else:
            self._stream = output  # type: ignore[assignment]
        self.path = str(output) if self._owns else getattr(output, "name", "<stream>")
        self._writer = Writer(
            self._stream, chunk_size=chunk_size, compression=COMPRESSIONS[compression]
        )
        self._chunk = ChunkBuffer.install(self._writer) if packed else None
        self.packed = self._chunk is not None
        self._writer.start(profile=PROFILE, library=library)
        self._stream.flush()  # a file killed at once is still a (empty) readable recording
        self.bytes_written = self._stream.tell()  # handed to the file so far (not the open chunk)
        self._schemas: dict[tuple[str, str, bytes], int] = {}
        self._channels: dict[str, int] = {}
        self._lanes: dict[str, Lane] = {}  # key -> what the fast path needs of it (chunk_buffer.Lane)
        self._metadata_names: dict[str, int] = {}
        self._last_flush: float | None = None
        self._flush_due = float("-inf")  # tick() does nothing before this monotonic time
        self._flushed_messages = 0
        self._pending = 0  # messages in the open chunk (kept only on the unpacked path)
        self.closed = False

    @property
    def pending(self) -> int:
        """Messages in the open chunk, not yet in the file."""
        return self._chunk.num_messages if self._chunk is not None else self._pending

    @property
    def message_count(self) -> int:
        return self._flushed_messages + self.pending

    def channel(self, spec: ChannelSpec) -> int:
        """The channel id of ``spec.topic``, registering its schema and channel on first use."""
        channel_id = self._channels.get(spec.topic)
        if channel_id is not None:
            return channel_id
        pending = self.pending
        schema_id = 0
        if spec.schema_encoding or spec.schema_name:
            key = (spec.schema_name, spec.schema_encoding, spec.schema_data)
            schema_id = self._schemas.get(key, 0)
            if not schema_id:
                schema_id = self._writer.register_schema(
                    name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data
                )
                self._schemas[key] = schema_id
        channel_id = self._writer.register_channel(
            topic=spec.topic, message_encoding=spec.message_encoding, schema_id=schema_id
        )
        self._channels[spec.topic] = channel_id
        if self._chunk is not None and self._stream.tell() != self.bytes_written:
            # The schema or channel record took the open chunk past chunk_size and the writer
            # closed it: its messages are in the file now.
            self._flushed_messages += pending
            self.bytes_written = self._stream.tell()
        return channel_id

    def write(
        self, spec: ChannelSpec, data: bytes, *, log_time: int, publish_time: int, sequence: int = 0
    ) -> None:
        """Append one message; times in integer nanoseconds. ``data`` is in the form the spec takes:
        as received for a spec from :func:`channel_spec_for`, as stored for one read from a file."""
        channel_id = self._channels.get(spec.topic) or self.channel(spec)
        if spec.from_wire is not None:
            data = spec.from_wire(data)
        if self._chunk is None:
            self._writer.add_message(
                channel_id=channel_id, log_time=log_time, data=data, publish_time=publish_time, sequence=sequence
            )
            self._pending += 1
            self.bytes_written = self._stream.tell()  # the writer closes chunks on size itself
        elif self._chunk.add(channel_id, log_time, publish_time, data, sequence) > self.chunk_size:
            self.flush()

    def write_received(self, items: Sequence[Received], start: int = 0) -> int:
        """Write ``items[start:]`` as the recorder received them: channel = key (its schema from
        :func:`~schemas.recording.channel_spec_for`), log time = receive time, publish time = the
        sensor time read from the message (:func:`~schemas.recording.sensor_time_ns`; the receive
        time when it has none).

        Returns how many were written: all of them, or fewer when a chunk was closed on size, so
        that the caller can rotate before going on. The messages go into the open chunk in place
        (:meth:`ChunkBuffer.append_received`), which is most of what makes the recorder's write
        path fast (docs/benchmarks.md, ## recording)."""
        chunk = self._chunk
        if chunk is None:
            for key, payload, encoding, log_time in items[start:]:
                publish_time = sensor_time_ns(kind_of(key), payload)
                self.write(channel_spec_for(key, encoding), payload, log_time=log_time,
                           publish_time=log_time if publish_time is None else publish_time)
            return len(items) - start
        written = chunk.append_received(items, start, self._lanes, self._new_lane, self.chunk_size)
        if written and len(chunk.buffer) > self.chunk_size:  # where the writer's own builder closes it
            self.flush()
        return written

    def _new_lane(self, key: str, encoding: str) -> tuple[Lane, bool]:
        """The lane of a key not written to yet in this file, and whether registering its channel
        closed the open chunk."""
        assert self._chunk is not None
        flushed = self.bytes_written
        spec = channel_spec_for(key, encoding)
        channel_id = self.channel(spec)
        lane = self._lanes[key] = (channel_id, self._chunk.entries(channel_id).append, SENSOR_TIME_NS.get(kind_of(key)),  # type: ignore[arg-type]
                                   spec.from_wire)
        return lane, self.bytes_written != flushed

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add a metadata record. Names are unique in a file: the n-th record of one name (n >= 2)
        is written as ``name#n`` (:func:`~schemas.recording.metadata_base_name` reads it back as ``name``)."""
        count = self._metadata_names[name] = self._metadata_names.get(name, 0) + 1
        self._writer.add_metadata(repeated_name(name, count), {str(k): str(v) for k, v in data.items()})
        self.bytes_written = self._stream.tell()

    def tick(self, now: float) -> bool:
        """Close the open chunk if ``flush_interval`` has passed since the last flush; ``now`` is a
        monotonic time in seconds. Returns whether it flushed."""
        if now < self._flush_due:
            return False
        if self._last_flush is None:
            self._last_flush, self._flush_due = now, now + self.flush_interval
            return False
        if self.pending:
            self.flush()
            self._last_flush, self._flush_due = now, now + self.flush_interval
            return True
        return False

    def flush(self) -> None:
        """Write the open chunk and hand everything to the operating system."""
        self._flushed_messages += self.pending
        self._writer.flush()
        self._pending = 0
        self.bytes_written = self._stream.tell()

    def close(self) -> None:
        """Finish the file (summary, index, footer); idempotent."""
        if self.closed:
            return
        self.closed = True
        self._flushed_messages += self.pending
        self._pending = 0
        self._writer.finish()
        self._stream.flush()
        self.bytes_written = self._stream.tell()
        if self._owns:
            self._stream.close()
