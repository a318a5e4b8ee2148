"""Reading a gearmon recording front to back with the mcap streaming reader, which needs no
index: a file cut short (a killed recorder) reads up to its cut, a damaged chunk ends the reading
like a cut (`gearmon recover` resynchronises past it). Readers get every message in its wire form
(:attr:`RecordedMessage.data`), whichever release wrote the file (the format: schemas/recording.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Iterator

from mcap.records import Channel, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader
from mcap.writer import MCAP0_MAGIC as MAGIC  # the 8 bytes every MCAP file starts with

from schemas.recording import ChannelSpec, metadata_base_name
from services.recording.errors import UnreadableRecording


def channel_spec_of(channel: Channel, schema: Schema | None) -> ChannelSpec:
    """The spec of a channel record of a file and its schema record (None: it has none)."""
    if schema is None:
        return ChannelSpec.stored(channel.topic, channel.message_encoding)
    return ChannelSpec.stored(channel.topic, channel.message_encoding, schema.name, schema.encoding, schema.data)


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
        if magic != MAGIC:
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
                    self.channels[record.id] = channel_spec_of(record, schemas.get(record.schema_id))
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


def _describe_stop(exc: Exception, offset: int) -> str:
    kind = type(exc).__name__
    if kind == "EndOfFile":
        return f"file ends inside a record (near byte {offset})"
    return f"unreadable record near byte {offset} ({kind}: {exc})"
