"""Recovering a truncated or damaged recording: every intact message of BROKEN rewritten into a
finished, indexed FIXED (what `gearmon recover` does; services/tools/recover.py has the whole
account for its user).

One pass over BROKEN (:func:`_scan`) reads it record by record and checks each one whole (a
chunk's CRC and every record inside it; a record must encode back to exactly the bytes it was read
from); what does not check out is a :class:`Damage`, and reading resumes at the next record that
does (:func:`_resync`). :func:`_rewrite` then writes every message of every intact chunk, with the
same channels, schemas, times and metadata, through the recorder's own writer.
"""

from __future__ import annotations

import json
import mmap
import re
import struct
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path

from mcap.data_stream import ReadDataStream, RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, McapRecord, Message,
    MessageIndex, Metadata, MetadataIndex, Schema, Statistics, SummaryOffset,
)
from mcap.stream_reader import get_chunk_data_stream

from services.recording.errors import UnreadableRecording
from services.recording.reader import MAGIC, channel_spec_of
from services.recording.writer import DEFAULT_COMPRESSION, RecordingWriter

_RECORD_HEADER = struct.Struct("<BQ")
RECORDS: dict[int, type[McapRecord]] = {
    Opcode.HEADER: Header, Opcode.FOOTER: Footer, Opcode.SCHEMA: Schema, Opcode.CHANNEL: Channel,
    Opcode.MESSAGE: Message, Opcode.CHUNK: Chunk, Opcode.MESSAGE_INDEX: MessageIndex,
    Opcode.CHUNK_INDEX: ChunkIndex, Opcode.ATTACHMENT: Attachment, Opcode.ATTACHMENT_INDEX: AttachmentIndex,
    Opcode.STATISTICS: Statistics, Opcode.METADATA: Metadata, Opcode.METADATA_INDEX: MetadataIndex,
    Opcode.SUMMARY_OFFSET: SummaryOffset, Opcode.DATA_END: DataEnd,
}
CHUNK_RECORDS = {op: RECORDS[op] for op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)}
# Where reading may resume after damage: records whose structure is strict enough that garbage does
# not pass for one (a chunk also has its CRC). Their first byte is looked for, then checked whole.
# A message index (the lost chunk's own, when it survived) says how many messages were lost.
RESYNC = re.compile(b"[" + re.escape(bytes([
    Opcode.CHUNK, Opcode.MESSAGE_INDEX, Opcode.METADATA, Opcode.SCHEMA, Opcode.CHANNEL,
])) + b"]")


class Unreadable(Exception):
    """A record that does not check out at an offset; the message says why."""

    def __init__(self, reason: str, runs_past_end: bool = False):
        super().__init__(reason)
        self.runs_past_end = runs_past_end


@dataclass(frozen=True)
class Damage:
    """A byte range of BROKEN that was skipped."""

    start: int  # offset of the first byte skipped
    end: int  # offset where reading resumed (the file size for a damaged or cut tail)
    reason: str
    lost_messages: int
    counted: bool  # True: lost_messages from the chunk's own message index; False: estimated from its size
    log_time_ns: tuple[int, int] | None = None  # the lost chunk's message times, when its framing was intact

    @property
    def bytes(self) -> int:
        return self.end - self.start


@dataclass(frozen=True)
class Recovery:
    messages: int
    channels: int
    truncated: bool  # the file ends in a cut or damaged record (no footer after the last good record)
    stop_reason: str | None
    damaged: tuple[Damage, ...] = ()
    unplaced_messages: int = 0  # in intact chunks, but on a channel whose definition was lost


def _read(buf, pos: int, end: int, kinds: dict[int, type[McapRecord]], check: bool = True) -> tuple[McapRecord, int]:
    """The record at ``buf[pos:]``, which must end by ``end`` and (``check``) encode back to exactly
    its bytes; returns it and the offset after it, or raises Unreadable."""
    if pos + _RECORD_HEADER.size > end:
        raise Unreadable("the file ends inside a record header", runs_past_end=True)
    opcode, length = _RECORD_HEADER.unpack_from(buf, pos)
    kind = kinds.get(opcode)
    if kind is None:
        raise Unreadable(f"no record starts here (opcode 0x{opcode:02x})")
    stop = pos + _RECORD_HEADER.size + length
    if stop > end:
        raise Unreadable(f"{kind.__name__} of {length} bytes runs past the end", runs_past_end=True)
    raw = bytes(buf[pos:stop])
    stream = ReadDataStream(BytesIO(raw[_RECORD_HEADER.size:]))
    try:
        record = kind.read(stream, length) if kind is Message else kind.read(stream)
        whole = stream.count == length
        if check and whole:
            builder = RecordBuilder()
            record.write(builder)
            whole = builder.end() == raw
    except Exception as exc:  # noqa: BLE001 - garbage makes any parser fail in its own way
        raise Unreadable(f"{kind.__name__} does not read ({type(exc).__name__}: {exc})") from None
    if not whole:
        raise Unreadable(f"{kind.__name__} does not read whole")
    return record, stop


def _chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The schema, channel and message records of a chunk, its CRC and every record checked."""
    try:
        stream, size = get_chunk_data_stream(chunk, validate_crc=True)
        data = stream.read(size)
    except Exception as exc:  # noqa: BLE001 - a CRC mismatch, a broken compressed block
        raise Unreadable(f"chunk does not decompress or check ({type(exc).__name__}: {exc})") from None
    if len(data) != chunk.uncompressed_size:
        raise Unreadable(f"chunk holds {len(data)} bytes, its header says {chunk.uncompressed_size}")
    records, pos = [], 0
    check = chunk.uncompressed_crc == 0  # a CRC that matched already vouches for every byte
    while pos < len(data):
        try:
            record, pos = _read(data, pos, len(data), CHUNK_RECORDS, check)
        except Unreadable as exc:
            raise Unreadable(f"record at {pos} inside the chunk: {exc}") from None
        records.append(record)
    return records


@dataclass
class _Scan:
    """What one front-to-back pass over BROKEN found."""

    library: str = ""
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    # read outside a checked chunk after damage: their bytes have nothing vouching for them
    tentative_schemas: dict[int, Schema] = field(default_factory=dict)
    tentative_channels: dict[int, Channel] = field(default_factory=dict)
    items: list = field(default_factory=list)  # in file order: (offset, end) of a good chunk, a Metadata, a Message
    damaged: list[dict] = field(default_factory=list)
    complete: bool = False
    data_end: bool = False  # the data section ended: what follows is the summary, rebuilt anyway
    summary_damaged: str | None = None
    indexed_bytes: int = 0  # bytes of good chunks and their message indexes
    indexed_messages: int = 0


def _scan(buf) -> _Scan:
    scan = _Scan()
    size = len(buf)
    pos = len(MAGIC)
    after_damage = False  # message indexes read now belong to the damaged chunk before them
    # Once something was damaged, messages are taken only from chunks whose CRC checked: a message
    # record outside one (the inside of a damaged chunk, read from a resync) has nothing vouching for it.
    untrusted = False
    while pos < size:
        start = pos
        try:
            record, pos = _read(buf, pos, size, RECORDS)
            if isinstance(record, Chunk):
                try:
                    inner = _chunk_records(record)
                except Unreadable as exc:
                    # Its framing holds only if a record starts where it says it ends (bytes
                    # removed inside it would have shifted everything after).
                    if pos < size and not _starts_record(buf, pos, size):
                        raise Unreadable(f"{exc}, and no record follows it") from None
                    scan.damaged.append({"start": start, "end": pos, "reason": f"chunk at byte {start}: {exc}",
                                         "indexed": 0, "framed": True,
                                         "log_time_ns": (record.message_start_time, record.message_end_time)})
                    after_damage = untrusted = True
                    continue
                after_damage = untrusted = False
                messages = 0
                for r in inner:
                    if isinstance(r, Schema):
                        scan.schemas[r.id] = r
                    elif isinstance(r, Channel):
                        scan.channels[r.id] = r
                    else:
                        messages += 1
                scan.items.append((start, pos))
                scan.indexed_bytes += pos - start
                scan.indexed_messages += messages
                continue
            if isinstance(record, MessageIndex):
                if after_damage:
                    scan.damaged[-1]["indexed"] += len(record.records)
                    scan.damaged[-1]["end"] = pos
                else:
                    scan.indexed_bytes += pos - start
                continue
            after_damage = False
            if untrusted and isinstance(record, (Message, Schema, Channel)):
                # The inside of a damaged chunk, read from a resync: part of the damage. A message
                # there has nothing vouching for its bytes; a definition is used only where no
                # better one survives.
                scan.damaged[-1]["end"] = pos
                after_damage = True
                if isinstance(record, Channel):
                    scan.tentative_channels[record.id] = record
                elif isinstance(record, Schema) and _plausible_schema(record):
                    scan.tentative_schemas[record.id] = record
            elif isinstance(record, Schema):
                scan.schemas[record.id] = record
            elif isinstance(record, Channel):
                scan.channels[record.id] = record
            elif isinstance(record, (Metadata, Message)):
                scan.items.append(record)
            elif isinstance(record, Header):
                scan.library = record.library
            elif isinstance(record, DataEnd):
                scan.data_end = True
            elif isinstance(record, Footer):
                scan.complete = True
                break
        except Unreadable as exc:
            if scan.data_end:  # only the summary and footer follow, and FIXED gets its own
                scan.summary_damaged = f"the summary is damaged at byte {start}, rebuilt ({exc})"
                break
            resume = _resync(buf, start + 1, size)
            reason = (f"the file ends inside a record (near byte {start}): {exc}"
                      if exc.runs_past_end and resume is None else f"unreadable record at byte {start}: {exc}")
            end = size if resume is None else resume
            if scan.damaged and scan.damaged[-1]["end"] == start:  # the same damage goes on
                scan.damaged[-1].update(end=end, framed=False)
            else:
                scan.damaged.append({"start": start, "end": end, "reason": reason, "indexed": 0, "framed": False,
                                     "log_time_ns": None})
            after_damage = untrusted = True
            if resume is None:
                break
            pos = resume
    return scan


def _plausible_schema(schema: Schema) -> bool:
    """A schema's data is opaque bytes; a JSON Schema at least has to be JSON."""
    if schema.encoding != "jsonschema":
        return True
    try:
        json.loads(schema.data)
    except ValueError:
        return False
    return True


def _starts_record(buf, pos: int, end: int) -> bool:
    try:
        record, _ = _read(buf, pos, end, RECORDS)
        if isinstance(record, Chunk):
            _chunk_records(record)
    except Unreadable:
        return False
    return True


def _resync(buf, pos: int, end: int) -> int | None:
    """The offset of the next record at or after ``pos`` that checks out whole, if any."""
    for match in RESYNC.finditer(buf, pos, end):
        at = match.start()
        if at + 9 > end or _RECORD_HEADER.unpack_from(buf, at)[1] > end - at - 9:
            continue  # the cheap test first: a length that fits in the file
        if _starts_record(buf, at, end):
            return at
    return None


def recover(broken: str | Path, fixed: str | Path, compression: str = DEFAULT_COMPRESSION) -> Recovery:
    """Copy every intact message of ``broken`` into a finished recording at ``fixed``."""
    if Path(broken).resolve() == Path(fixed).resolve():
        raise UnreadableRecording("FIXED must be a different file from BROKEN")
    try:
        f = open(broken, "rb")
    except OSError as exc:
        raise UnreadableRecording(f"cannot read {broken}: {exc.strerror or exc}") from exc
    with f:
        if f.read(len(MAGIC)) != MAGIC:
            raise UnreadableRecording(f"{broken} is not an MCAP file (bad magic bytes)")
        try:
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError) as exc:
            raise UnreadableRecording(f"cannot read {broken}: {exc}") from exc
        with buf:
            try:
                return _rewrite(buf, fixed, compression)
            except OSError:
                # A FIXED that could not be finished is no recording: leave none behind (a device
                # such as /dev/full is not a file and is left alone).
                if Path(fixed).is_file():
                    Path(fixed).unlink()
                raise


def _rewrite(buf, fixed: str | Path, compression: str) -> Recovery:
    scan = _scan(buf)
    schemas = {**scan.tentative_schemas, **scan.schemas}
    channels = {**scan.tentative_channels, **scan.channels}
    specs = {cid: channel_spec_of(c, schemas.get(c.schema_id)) for cid, c in channels.items()}
    writer = RecordingWriter(fixed, compression=compression, library=f"gearmon recover ({scan.library or 'unknown'})")
    count = unplaced = 0
    used: set[int] = set()
    try:
        for item in scan.items:
            if isinstance(item, Metadata):
                writer.add_metadata(item.name, item.metadata)
                continue
            if isinstance(item, Message):
                messages = [item]
            else:
                chunk, _ = _read(buf, item[0], item[1], RECORDS)
                messages = [r for r in _chunk_records(chunk) if isinstance(r, Message)]
            for m in messages:
                spec = specs.get(m.channel_id)
                if spec is None:
                    unplaced += 1
                    continue
                writer.write(spec, m.data, log_time=m.log_time, publish_time=m.publish_time, sequence=m.sequence)
                used.add(m.channel_id)
                count += 1
    finally:
        writer.close()
    per_message = scan.indexed_bytes / scan.indexed_messages if scan.indexed_messages else None
    damaged = []
    for d in scan.damaged:
        if d["framed"] and d["indexed"]:  # one whole chunk, its own index read
            lost, exact = d["indexed"], True
        else:  # what its size suggests, and at least what a surviving index lists
            estimate = round((d["end"] - d["start"]) / per_message) if per_message else 0
            lost, exact = max(estimate, d["indexed"]), False
        damaged.append(Damage(d["start"], d["end"], d["reason"], lost, exact, d["log_time_ns"]))
    tail = damaged[-1] if damaged and damaged[-1].end == len(buf) else None
    truncated = not (scan.complete or scan.data_end) or tail is not None
    if tail is not None:
        stop_reason = tail.reason
    elif scan.complete:
        stop_reason = None
    else:
        stop_reason = scan.summary_damaged or ("the file ends after its data, without a footer" if scan.data_end
                                               else "the file ends without a footer")
    return Recovery(count, len(used), truncated, stop_reason, tuple(damaged), unplaced)
