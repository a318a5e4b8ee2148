"""MCAP recordings of gearmon traffic: the writer the recorder and `recover` share, and a reader
that survives a truncated file.

A recording has one channel per Zenoh key. Each channel carries the schema of its message kind
(``jsonschema`` for the JSON messages; for the acceleration, the chunk as a protobuf message with
its FileDescriptorSet, :mod:`schemas.accel_protobuf`, where 0.1.0 stored the binary wire layout as
it came), log time is the time the message was received and publish time is its sensor time (for
status messages, which come from several nodes' clocks, the receive time: one timebase a topic).
Readers get every message in its wire form (:attr:`RecordedMessage.data`), whichever release wrote
the file. Chunks are closed
on size and on a time bound, so a recorder killed with SIGKILL loses at most the last
``flush_interval`` seconds: every completed chunk is readable with the streaming reader
(:class:`RecordingReader`), and `gearmon recover` rewrites such a file into an indexed one.
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass, field
from pathlib import Path
from functools import lru_cache
from typing import IO, Callable, Iterator, NamedTuple, Optional, Sequence

import msgspec
from mcap.data_stream import RecordBuilder
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Footer, Header, Message, MessageIndex, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

import schemas
from schemas import accel_chunk, accel_protobuf, keys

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
PROFILE = "gearmon"
# Name of the metadata record that describes the recording itself (version, parameters, keys).
RECORDING_METADATA = "gearmon.recording"


# The n-th metadata record of one name in a file is named name#n (n >= 2): MCAP readers that merge
# records by name (Rerun's) see each once. '#' is in no gearbox id and no record name of gearmon.
REPEAT_MARK = "#"
_REPEAT = re.compile(r"#[0-9]+$")


def metadata_base_name(name: str) -> str:
    """The name a metadata record was added under: ``gearmon.monitor_state/gb1#3`` ->
    ``gearmon.monitor_state/gb1`` (0.1.0 repeated names as they were; they come back unchanged)."""
    return _REPEAT.sub("", name)


class RecordingError(Exception):
    """A recording that cannot be opened, read or written; the message is one clear line."""


class UnreadableRecording(RecordingError):
    """An input recording that is missing or is no MCAP file: bad input (exit code 2), where a
    recording that cannot be written is a failure of the output (exit code 1)."""


@dataclass(frozen=True)
class ChannelSpec:
    """What a channel carries: its topic (the Zenoh key) and the schema of its messages.

    ``from_wire`` (set by :func:`channel_spec_for`) turns a payload as received into the form the
    file stores; ``to_wire`` (set when read from a file) turns a stored message back. None: the
    same bytes."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    from_wire: Optional[Callable[[bytes], bytes]] = field(default=None, compare=False, repr=False)
    to_wire: Optional[Callable[[bytes], bytes]] = field(default=None, compare=False, repr=False)

    @classmethod
    def from_records(cls, channel: Channel, schema: Schema | None) -> "ChannelSpec":
        if schema is None:
            return cls(channel.topic, channel.message_encoding, "", "", b"")
        to_wire = None
        if (channel.message_encoding, schema.encoding, schema.name) == ACCEL_PROTOBUF:
            to_wire = _accel_to_wire
        return cls(channel.topic, channel.message_encoding, schema.name, schema.encoding, schema.data, to_wire=to_wire)


# A Message record: opcode, record length, channel id, sequence, log time, publish time, then the data.
pack_message_header = struct.Struct("<BQHIQQ").pack
MESSAGE_OPCODE = int(Opcode.MESSAGE)
MESSAGE_FIELDS = 2 + 4 + 8 + 8  # the record length counts what follows opcode and length


class PackedMessageIndex(MessageIndex):
    """A chunk's Message Index for one channel, its (log time, offset) pairs kept as one flat list
    and written as one ``struct.pack`` (the mcap record writes two fields a call, each a pack)."""

    def write(self, stream: RecordBuilder) -> None:
        flat = self.records
        n = len(flat)  # record: opcode, length, channel id, length of the entries, entries
        stream.write(struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 2 + 4 + 8 * n, self.channel_id, 8 * n, *flat))


class ChunkBuffer:
    """The open chunk of a :class:`RecordingWriter`: Message records packed into one bytearray,
    each channel's message index a flat list, the file's statistics updated once per chunk.

    It stands in for the chunk builder of the mcap ``Writer`` (``mcap._chunk_builder.ChunkBuilder``:
    ``count``, ``num_messages``, ``add_schema``, ``add_channel``, ``end``, ``message_start_time``,
    ``message_end_time``, ``message_indices``, ``reset``), so the writer still frames, compresses and
    indexes the chunk and writes the header, schemas, channels, metadata, statistics, chunk indexes,
    summary and footer itself. What it does not do is Python per message: appending one is a
    ``struct.pack`` and three appends (:meth:`add`, or inline in :meth:`RecordingWriter.write_received`
    on ``buffer`` and ``entries(channel_id)``). The bytes are the ones the writer's own builder
    writes.
    """

    def __init__(self, statistics: Statistics):
        self.buffer = bytearray()
        # channel id -> [log_time, offset, log_time, offset, ...] of its messages in this chunk; the
        # lists live as long as the chunk buffer (emptied, not replaced, by reset()).
        self._entries: dict[int, list[int]] = {}
        self.message_start_time = 0
        self.message_end_time = 0
        self.message_indices: dict[int, PackedMessageIndex] = {}
        self._statistics = statistics

    def entries(self, channel_id: int) -> list[int]:
        """The flat (log time, offset) list of ``channel_id`` to extend for each message appended."""
        entries = self._entries.get(channel_id)
        if entries is None:
            entries = self._entries[channel_id] = []
        return entries

    @property
    def count(self) -> int:
        return len(self.buffer)

    @property
    def num_messages(self) -> int:
        return sum(map(len, self._entries.values())) // 2

    def add_schema(self, schema: Schema) -> None:
        self._add_record(schema)

    def add_channel(self, channel: Channel) -> None:
        self._add_record(channel)

    def _add_record(self, record: Schema | Channel) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self.buffer += builder.end()

    def add(self, channel_id: int, log_time: int, publish_time: int, data: bytes, sequence: int = 0) -> int:
        """Append one Message record (times in integer nanoseconds); returns the chunk's size in
        bytes, for the caller to close it."""
        buffer = self.buffer
        self.entries(channel_id).extend((log_time, len(buffer)))
        buffer += pack_message_header(MESSAGE_OPCODE, MESSAGE_FIELDS + len(data), channel_id, sequence, log_time, publish_time)
        buffer += data
        return len(buffer)

    def add_message(self, message: Message) -> None:
        raise TypeError("ChunkBuffer takes messages through add(), which keeps the statistics per chunk")

    def end(self) -> bytearray:
        """The chunk's records (the buffer itself, not a copy: the writer copies it into the Chunk
        record before it calls reset()); sets the chunk's time span and message indexes and adds
        its messages to the file's statistics (as the writer's add_message does message by message)."""
        # In the order of each channel's first message (offsets are unique), as the writer's own
        # builder orders them.
        used = sorted([(entries[1], channel_id, entries) for channel_id, entries in self._entries.items() if entries])
        log_times = [entries[0::2] for _, _, entries in used]
        start, end = min(map(min, log_times)), max(map(max, log_times))
        self.message_start_time, self.message_end_time = start, end
        stats = self._statistics
        stats.message_start_time = start if stats.message_count == 0 else min(start, stats.message_start_time)
        stats.message_end_time = max(end, stats.message_end_time)
        for _, channel_id, entries in used:
            stats.channel_message_counts[channel_id] += len(entries) // 2
            stats.message_count += len(entries) // 2
            self.message_indices[channel_id] = PackedMessageIndex(channel_id, list(entries))
        return self.buffer

    def reset(self) -> None:
        self.buffer.clear()
        for entries in self._entries.values():
            entries.clear()
        self.message_indices = {}
        self.message_start_time = self.message_end_time = 0

    @classmethod
    def install(cls, writer: Writer) -> "ChunkBuffer | None":
        """Put a ChunkBuffer in place of ``writer``'s chunk builder; None when this mcap version's
        writer is not built the way this relies on (then the writer's own per-message path is used)."""
        builder = getattr(writer, "_Writer__chunk_builder", None)
        statistics = getattr(writer, "_Writer__statistics", None)
        if (
            builder is None
            or not isinstance(statistics, Statistics)
            or not all(hasattr(builder, name) for name in ("record_writer", "message_indices", "num_messages"))
        ):
            return None
        chunk = cls(statistics)
        writer._Writer__chunk_builder = chunk  # type: ignore[attr-defined]
        return chunk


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
        # key -> (channel id, append to its entries in the open chunk, SENSOR_SECONDS of its kind,
        # the spec's from_wire)
        self._lanes: dict[str, tuple] = {}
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
        :func:`channel_spec_for`), log time = receive time, publish time = the sensor time read from
        the message (:func:`sensor_time_ns`; the receive time when it has none).

        Returns how many were written: all of them, or fewer when a chunk was closed on size, so
        that the caller can rotate before going on. The loop appends to the chunk in place, which
        is most of what makes the recorder's write path fast (docs/benchmarks.md, ## recording)."""
        chunk = self._chunk
        if chunk is None:
            for key, payload, encoding, log_time in items[start:]:
                publish_time = sensor_time_ns(kind_of(key), payload)
                self.write(channel_spec_for(key, encoding), payload, log_time=log_time,
                           publish_time=log_time if publish_time is None else publish_time)
            return len(items) - start
        # Everything the loop touches is a local: this loop is the recorder's cost per message.
        lanes, buffer, chunk_size = self._lanes, chunk.buffer, self.chunk_size
        pack, opcode, fields, limit, errors = pack_message_header, MESSAGE_OPCODE, MESSAGE_FIELDS, NS_LIMIT, SENSOR_TIME_ERRORS
        written = 0
        for key, payload, encoding, log_time in items[start:] if start else items:
            lane = lanes.get(key)
            if lane is None:
                flushed = self.bytes_written
                spec = channel_spec_for(key, encoding)
                channel_id = self.channel(spec)
                lane = lanes[key] = (channel_id, chunk.entries(channel_id).append, SENSOR_SECONDS.get(kind_of(key)), spec.from_wire)  # type: ignore[arg-type]
                if self.bytes_written != flushed:  # registering it closed a chunk
                    break
            channel_id, entry, seconds_of, stored = lane
            offset = len(buffer)
            # publish time: sensor_time_ns(kind, payload), inline
            if seconds_of is None:
                publish_time = log_time
            else:
                try:
                    publish_time = round(seconds_of(payload) * 1e9)  # type: ignore[operator]
                    if not 0 <= publish_time < limit:
                        publish_time = log_time
                except errors:
                    publish_time = log_time
            if stored is not None:
                payload = stored(payload)
            entry(log_time)
            entry(offset)
            buffer += pack(opcode, fields + len(payload), channel_id, 0, log_time, publish_time)
            buffer += payload
            written += 1
            if len(buffer) > chunk_size:  # where the writer's own builder closes it
                self.flush()
                break
        return written

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add a metadata record. Names are unique in a file: the n-th record of one name (n >= 2)
        is written as ``name#n`` (:func:`metadata_base_name` reads it back as ``name``)."""
        count = self._metadata_names[name] = self._metadata_names.get(name, 0) + 1
        if count > 1:
            name = f"{name}{REPEAT_MARK}{count}"
        self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})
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


@dataclass
class RecordedMessage:
    """One recorded message; ``data`` is the payload as it travelled on Zenoh (for the
    acceleration: the binary chunk, whether the file stores it so or as protobuf)."""

    topic: str
    channel: ChannelSpec
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclass
class RecordingReader:
    """Reads a recording front to back with the streaming reader, which needs no index.

    Iterating :meth:`messages` yields every message in file order (= receive order for files the
    recorder wrote). A file that ends early, as after a SIGKILL, yields every message of its
    complete chunks and then sets ``truncated`` with the reason in ``stop_reason``; metadata
    records are collected in ``metadata`` as they pass.
    """

    path: str
    # by name (metadata_base_name: a repeat's number dropped), the last one wins
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    metadata_records: list[tuple[str, dict[str, str]]] = field(default_factory=list)  # in file order, base names
    channels: dict[int, ChannelSpec] = field(default_factory=dict)
    statistics: Statistics | None = None
    complete: bool = False
    truncated: bool = False
    stop_reason: str | None = None
    library: str = ""

    def __post_init__(self) -> None:
        self.path = str(self.path)
        try:
            with open(self.path, "rb") as f:
                magic = f.read(8)
        except OSError as exc:
            raise UnreadableRecording(f"cannot read {self.path}: {exc.strerror or exc}") from exc
        if magic != b"\x89MCAP0\r\n":
            raise UnreadableRecording(f"{self.path} is not an MCAP file (bad magic bytes)")

    def messages(self) -> Iterator[RecordedMessage]:
        schemas: dict[int, Schema] = {}
        with open(self.path, "rb") as f:
            # Chunk CRCs are checked: a damaged chunk ends the reading like a cut (stop_reason says so).
            records = StreamReader(f, validate_crcs=True, record_size_limit=1 << 31).records
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except Exception as exc:  # noqa: BLE001 - damaged bytes make each parser fail its own way
                    # EndOfFile, a cut length field, a cut or corrupt chunk, a broken zstd block
                    # (zstandard.ZstdError) or lz4 frame: keep what was read.
                    self.truncated = True
                    self.stop_reason = _describe_stop(exc, f.tell())
                    break
                if isinstance(record, Message):
                    spec = self.channels.get(record.channel_id)
                    if spec is None:
                        self.truncated = True
                        self.stop_reason = f"message on unknown channel {record.channel_id}"
                        break
                    data = record.data if spec.to_wire is None else spec.to_wire(record.data)
                    yield RecordedMessage(spec.topic, spec, record.log_time, record.publish_time, record.sequence, data)
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    self.channels[record.id] = ChannelSpec.from_records(
                        record, schemas.get(record.schema_id)
                    )
                elif isinstance(record, Metadata):
                    name = metadata_base_name(record.name)
                    self.metadata[name] = dict(record.metadata)
                    self.metadata_records.append((name, dict(record.metadata)))
                elif isinstance(record, Statistics):
                    self.statistics = record
                elif isinstance(record, Footer):
                    self.complete = True
                elif isinstance(record, Header):
                    self.library = record.library


# Message kind of a key (schemas.keys.topic_of) -> name of its schema in schemas/json/.
SCHEMA_OF_KIND = {
    "accel": "accel_chunk",
    "tach": "tach",
    "feature": "feature_sample",
    "chart": "chart_point",
    "alarm": "alarm",
    "status": "node_status",
    "state": "monitor_state",
}
# Message encoding under which 0.1.0 recorded the binary acceleration chunk as it came (layout in
# schemas/accel_chunk.md; the channel's jsonschema carries the header layout under
# "x-gearmon-encoding"). Readers still take it; the recorder now writes ACCEL_PROTOBUF.
ACCEL_ENCODING = "gearmon.accel_chunk"
# (message encoding, schema encoding, schema name) of the acceleration channels written now.
ACCEL_PROTOBUF = ("protobuf", "protobuf", accel_protobuf.SCHEMA_NAME)


def _accel_to_wire(data: bytes) -> bytes:
    """A recorded protobuf AccelChunk as the binary chunk; bytes that are not one are given back
    as they are (a reader then counts them undecodable, as for any bad chunk)."""
    try:
        return accel_protobuf.to_wire(data)
    except accel_chunk.ChunkDecodeError:
        return bytes(data)
_SENSOR_TIME_OFFSET = accel_chunk.HEADER_DTYPE.fields["sensor_time_s"][1]
# magic, sensor_time_s of an acceleration chunk header (HEADER_SIZE bytes)
_unpack_accel_time = struct.Struct(
    f"<4s{_SENSOR_TIME_OFFSET - 4}xd{accel_chunk.HEADER_SIZE - _SENSOR_TIME_OFFSET - 8}x"
).unpack_from


@lru_cache(maxsize=None)
def _schema_file(name: str) -> bytes:
    return (Path(schemas.__file__).with_name("json") / f"{name}.schema.json").read_bytes()


def kind_of(key: str) -> str | None:
    """The message kind of a gearmon key ('accel', 'alarm', ...), or None for a foreign key."""
    try:
        kind = keys.topic_of(key)
    except ValueError:
        return None
    return kind if kind in SCHEMA_OF_KIND else None


def channel_spec_for(key: str, encoding: str = "") -> ChannelSpec:
    """The channel of a gearmon key: its message kind's schema from schemas/json/. A key outside
    the gearmon key space is recorded without a schema, under the encoding it arrived with."""
    kind = kind_of(key)
    if kind is None:
        return ChannelSpec(key, encoding or "application/octet-stream", "", "", b"")
    if kind == "accel":
        message_encoding, schema_encoding, schema_name = ACCEL_PROTOBUF
        return ChannelSpec(key, message_encoding, schema_name, schema_encoding, accel_protobuf.FILE_DESCRIPTOR_SET,
                           from_wire=accel_protobuf.from_wire)
    name = SCHEMA_OF_KIND[kind]
    return ChannelSpec(key, "json", f"gearmon.{name}", "jsonschema", _schema_file(name))


# The sensor time of a JSON message is one or two of its fields. msgspec decodes just those (the
# other fields are skipped, not built: about 10x cheaper than json.loads on our messages) and gives
# json.loads's values for every payload it accepts that is ASCII (it does not check the UTF-8 of the
# strings it skips; json.loads does). Anything else, or anything it refuses (NaN, a missing or
# non-numeric field, ...), goes to json.loads, whose answer is then the one, as it always was
# (tests/test_record_fast.py holds the two equal).
class _WindowEnd(msgspec.Struct, gc=False):  # numbers only: nothing for the GC to track
    window_end_s: int | float


class _TachBlock(msgspec.Struct, gc=False):
    block_start_index: int | float
    sample_rate: int | float


def _field_seconds(fields: type[msgspec.Struct]) -> Callable[[bytes], float]:
    (name,) = fields.__struct_fields__
    decode = msgspec.json.Decoder(fields).decode

    def seconds(payload: bytes) -> float:
        if payload.isascii():
            try:
                return getattr(decode(payload), name)
            except msgspec.MsgspecError:
                pass
        return float(json.loads(payload)[name])

    return seconds


_decode_tach = msgspec.json.Decoder(_TachBlock).decode


def _tach_seconds(payload: bytes) -> float:
    if payload.isascii():
        try:
            block = _decode_tach(payload)
            return block.block_start_index / block.sample_rate
        except msgspec.MsgspecError:
            pass
    message = json.loads(payload)
    return float(message["block_start_index"] / message["sample_rate"])


def _accel_seconds(payload: bytes) -> float | None:
    # Only the magic and the time field of the header, in the documented layout (a full decode
    # costs more than the MCAP write of the message); struct.error for a payload shorter than it.
    magic, seconds = _unpack_accel_time(payload)
    return seconds if magic == accel_chunk.MAGIC else None


# Message kind -> the sensor time of its messages in seconds (None or an exception: it has none):
# acceleration: its first sample; tach: its first covered sample; features, chart points and
# alarms: the end of their window (when the value became known). Other kinds have none and get the
# receive time: the status (several nodes publish on one status key, each with its own clock, so
# their wall_time_s would interleave out of order; the recorder's clock is one timebase), the
# state answer, foreign keys.
SENSOR_SECONDS: dict[str, Callable[[bytes], float | None]] = {
    "accel": _accel_seconds,
    "tach": _tach_seconds,
    "feature": _field_seconds(_WindowEnd),
    "chart": _field_seconds(_WindowEnd),
    "alarm": _field_seconds(_WindowEnd),
}
# What reading a sensor time may raise on a bad payload: it then has none.
SENSOR_TIME_ERRORS = (ValueError, KeyError, TypeError, ZeroDivisionError, OverflowError, RecursionError, struct.error)
NS_LIMIT = 1 << 64  # an MCAP time is an unsigned 64-bit integer


def sensor_time_ns(kind: str | None, payload: bytes) -> int | None:
    """The sensor time of one message of ``kind`` in integer ns (see SENSOR_SECONDS), or None if it
    has none or it cannot be read (RecordingWriter.write_received does the same inline)."""
    seconds_of = SENSOR_SECONDS.get(kind)  # type: ignore[arg-type]
    if seconds_of is None:
        return None
    try:
        ns = round(seconds_of(payload) * 1e9)  # type: ignore[operator]
    except SENSOR_TIME_ERRORS:
        return None
    return ns if 0 <= ns < NS_LIMIT else None


def _describe_stop(exc: Exception, offset: int) -> str:
    kind = type(exc).__name__
    if kind == "EndOfFile":
        return f"file ends inside a record (near byte {offset})"
    return f"unreadable record near byte {offset} ({kind}: {exc})"


def metadata_json(value: object) -> str:
    """A metadata value: MCAP metadata maps strings to strings, so structures go in as JSON."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"))
