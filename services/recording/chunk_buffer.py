"""The recorder's fast path into the open chunk of an mcap ``Writer``.

The mcap ``Writer`` writes the file's structure (header, schemas, channels, metadata, chunk
records, chunk and message indexes, statistics, summary, footer, CRCs), but its own chunk builder
costs several Python calls per message (a Message record object, its ``write``, two packs per
message-index entry, the statistics updated message by message): the recorder's write path was 0.09
of a raw file write with it, 0.44-0.47 with this one (docs/benchmarks.md, ``## recording``).
:class:`ChunkBuffer` takes its place: each Message record is one ``struct.pack`` appended to one
bytearray, each channel's message index a flat list written as one record, the statistics added
once per chunk, and :meth:`ChunkBuffer.append_received` is the recorder's loop over a batch.

This is the only module that touches the mcap writer's private API. There is no public way to
hand the ``Writer`` a chunk builder, so :meth:`ChunkBuffer.install` replaces its name-mangled
``_Writer__chunk_builder`` and updates its ``_Writer__statistics``. What the ``Writer`` calls on
its chunk builder (``count``, ``num_messages``, ``add_schema``, ``add_channel``, ``end``,
``message_start_time``, ``message_end_time``, ``message_indices``, ``reset``) and the two private
attributes were checked to be the same in the mcap sources of 1.0.0, 1.1.0, 1.2.1, 1.3.0, 1.4.0,
1.5.0 and 1.6.0, and tests/test_record_fast.py (the files byte for byte against the plain
writer's) passes with 1.5.0 and 1.6.0 (pyproject.toml asks for >= 1.5: ``Writer.flush``, which
RecordingWriter closes chunks on time with, came in 1.5.0). ``install`` checks that they are
there and gives None otherwise (the writer's own path is then used: the same bytes, slower), so
a release that changes them is caught, not silently miswritten.
"""

from __future__ import annotations

import struct
from typing import Callable, Sequence

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import Channel, Message, MessageIndex, Schema, Statistics
from mcap.writer import Writer

# A Message record: opcode, record length, channel id, sequence, log time, publish time, then the data.
pack_message_header = struct.Struct("<BQHIQQ").pack
MESSAGE_OPCODE = int(Opcode.MESSAGE)
MESSAGE_FIELDS = 2 + 4 + 8 + 8  # the record length counts what follows opcode and length

# What the recorder keeps per key while a file is open: the channel id, the append of its entries
# in the open chunk, the sensor time of its kind (schemas.recording.SENSOR_TIME_NS; None: the
# receive time) and the channel spec's from_wire (None: stored as received).
Lane = tuple[int, Callable[[int], None], "Callable[[bytes], int | None] | None", "Callable[[bytes], bytes] | None"]


class PackedMessageIndex(MessageIndex):
    """A chunk's Message Index for one channel, its (log time, offset) pairs kept as one flat list
    and written as one ``struct.pack`` (the mcap record writes two fields a call, each a pack)."""

    def write(self, stream: RecordBuilder) -> None:
        flat = self.records
        n = len(flat)  # record: opcode, length, channel id, length of the entries, entries
        stream.write(struct.pack(f"<BQHI{n}Q", Opcode.MESSAGE_INDEX, 2 + 4 + 8 * n, self.channel_id, 8 * n, *flat))


class ChunkBuffer:
    """The open chunk of a :class:`~services.recording.writer.RecordingWriter`: Message records
    packed into one bytearray, each channel's message index a flat list, the file's statistics
    updated once per chunk.

    It stands in for the chunk builder of the mcap ``Writer`` (``mcap._chunk_builder.ChunkBuilder``),
    so the writer still frames, compresses and indexes the chunk. What it does not do is Python per
    message: appending one is a ``struct.pack`` and three appends (:meth:`add`, or inline in
    :meth:`append_received`). The bytes are the ones the writer's own builder writes.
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

    def entries(self, channel_id: int) -> list[int]:
        """The flat (log time, offset) list of ``channel_id`` to extend for each message appended."""
        entries = self._entries.get(channel_id)
        if entries is None:
            entries = self._entries[channel_id] = []
        return entries

    # What the mcap Writer calls on its chunk builder.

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

    # The two ways messages come in.

    def add(self, channel_id: int, log_time: int, publish_time: int, data: bytes, sequence: int = 0) -> int:
        """Append one Message record (times in integer nanoseconds); returns the chunk's size in
        bytes, for the caller to close it."""
        buffer = self.buffer
        self.entries(channel_id).extend((log_time, len(buffer)))
        buffer += pack_message_header(MESSAGE_OPCODE, MESSAGE_FIELDS + len(data), channel_id, sequence, log_time, publish_time)
        buffer += data
        return len(buffer)

    def append_received(
        self,
        items: Sequence[tuple[str, bytes, str, int]],
        start: int,
        lanes: dict[str, Lane],
        new_lane: Callable[[str, str], tuple[Lane, bool]],
        chunk_size: int,
    ) -> int:
        """Append ``items[start:]`` (key, payload, encoding, receive time in ns) as the recorder
        received them: log time = receive time, publish time = the sensor time of the lane (the
        receive time when it has none). A key without a lane gets one from ``new_lane(key,
        encoding)`` -> (lane, whether registering its channel closed the open chunk).

        Stops after the message that takes the chunk past ``chunk_size`` (the caller closes it,
        where the writer's own builder closes it) and before a message whose channel registration
        closed the chunk (the caller may rotate first). Returns how many were appended."""
        # Everything the loop touches is a local: this loop is the recorder's cost per message.
        buffer = self.buffer
        pack, opcode, fields = pack_message_header, MESSAGE_OPCODE, MESSAGE_FIELDS
        written = 0
        for key, payload, encoding, log_time in items[start:] if start else items:
            lane = lanes.get(key)
            if lane is None:
                lane, closed = new_lane(key, encoding)
                if closed:
                    break
            channel_id, entry, ns_of, stored = lane
            offset = len(buffer)
            publish_time = log_time if ns_of is None else ns_of(payload)
            if publish_time is None:
                publish_time = log_time
            if stored is not None:
                payload = stored(payload)
            entry(log_time)
            entry(offset)
            buffer += pack(opcode, fields + len(payload), channel_id, 0, log_time, publish_time)
            buffer += payload
            written += 1
            if len(buffer) > chunk_size:
                break
        return written
