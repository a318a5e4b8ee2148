"""The format of a gearmon recording (an MCAP file): what each channel carries, the metadata
records and their names, and the publish time of every message kind.

A recording has one channel per Zenoh key. Each channel carries the schema of its message kind
(``jsonschema`` for the JSON messages; for the acceleration, the chunk as a protobuf message with
its FileDescriptorSet, :mod:`schemas.accel_protobuf`, where 0.1.0 stored the binary wire layout as
it came). Log time is the time the message was received; publish time is its sensor time
(:func:`sensor_time_ns`; for status messages, which come from several nodes' clocks, the receive
time: one timebase a topic). Metadata records describe the recording (:data:`RECORDING_METADATA`),
each monitor's state (:data:`MONITOR_METADATA_PREFIX` + gearbox) and each source
(:data:`SOURCE_METADATA_PREFIX` + gearbox).

Defined here, once, for the writer and readers of services/recording/ and for every tool that
reads a recording (view, analyze, replay, inspect); nothing here reads or writes MCAP itself.
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable, Optional

import msgspec

from schemas import accel_chunk, accel_protobuf, keys

PROFILE = "gearmon"  # the MCAP header's profile

# ----------------------------------------------------------------------------------------------
# Metadata records

# The record that describes the recording itself (version, parameters, keys).
RECORDING_METADATA = "gearmon.recording"
# gearmon.monitor_state/<gearbox>: a monitor's state, from its gearmon/<gearbox>/state queryable.
MONITOR_METADATA_PREFIX = "gearmon.monitor_state/"
# gearmon.source/<gearbox>: what produced the gearbox's data, from gearmon/<gearbox>/source.
SOURCE_METADATA_PREFIX = "gearmon.source/"
# gearmon.query_error/<state|source>: a query of the nodes that failed while recording.
QUERY_ERROR_PREFIX = "gearmon.query_error/"

# The n-th metadata record of one name in a file is named name#n (n >= 2): MCAP readers that merge
# records by name (Rerun's) see each once. '#' is in no gearbox id and no record name of gearmon.
REPEAT_MARK = "#"
_REPEAT = re.compile(r"#[0-9]+$")


def repeated_name(name: str, count: int) -> str:
    """The name the ``count``-th record of ``name`` in a file is written under (count from 1)."""
    return name if count <= 1 else f"{name}{REPEAT_MARK}{count}"


def metadata_base_name(name: str) -> str:
    """The name a metadata record was added under: ``gearmon.monitor_state/gb1#3`` ->
    ``gearmon.monitor_state/gb1`` (0.1.0 repeated names as they were; they come back unchanged)."""
    return _REPEAT.sub("", name)


def recording_record(
    *, gearmon_version: str, keys: str, compression: str, chunk_size: int, flush_interval_s: float, started_unix_s: float
) -> dict[str, str]:
    """The :data:`RECORDING_METADATA` record: what wrote the file, what it subscribed to, how its
    chunks are made, when it started, and what its two times mean."""
    return {
        "gearmon_version": gearmon_version,
        "keys": keys,
        "compression": compression,
        "chunk_size": str(chunk_size),
        "flush_interval_s": str(flush_interval_s),
        "started_unix_s": f"{started_unix_s:.6f}",
        "log_time": "receive time, ns since the Unix epoch",
        "publish_time": "sensor time, ns since the stream start (status: receive time)",
    }


def monitor_state_record(key: str, text: str) -> tuple[str, dict[str, str]] | None:
    """The metadata record of one answer of gearmon/<gearbox>/state: its phase, baseline and the
    whole MonitorState as JSON; None for an answer that is not a state."""
    try:
        state = json.loads(text)
        gearbox = keys.gearbox_of(key)
        phase, baseline = state.get("phase", ""), state.get("baseline")
    except (ValueError, AttributeError):
        return None
    return MONITOR_METADATA_PREFIX + gearbox, {
        "gearbox": gearbox, "phase": str(phase), "baseline": json.dumps(baseline), "monitor_state": text,
    }


def source_record(key: str, text: str) -> tuple[str, dict[str, str]] | None:
    """The metadata record of one answer of gearmon/<gearbox>/source: the source's role and the
    whole Source (schemas/json/source.schema.json) as JSON; None for an answer that is not one."""
    try:
        source = json.loads(text)
        gearbox = keys.gearbox_of(key)
        role = source.get("role", "")
    except (ValueError, AttributeError):
        return None
    return SOURCE_METADATA_PREFIX + gearbox, {"gearbox": gearbox, "role": str(role), "source": text}


# Asked of the nodes when a file starts and ends (and when a phase changes): the query, and the
# record made of each answer.
QUERIED_METADATA = ((keys.state("*"), monitor_state_record), (keys.source("*"), source_record))

# ----------------------------------------------------------------------------------------------
# Channels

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


@dataclass(frozen=True)
class ChannelSpec:
    """What a channel carries: its topic (the Zenoh key) and the schema of its messages.

    ``from_wire`` (set by :func:`channel_spec_for`) turns a payload as received into the form the
    file stores; ``to_wire`` (set by :meth:`stored`, for a channel read from a file) turns a stored
    message back. None: the same bytes."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    from_wire: Optional[Callable[[bytes], bytes]] = field(default=None, compare=False, repr=False)
    to_wire: Optional[Callable[[bytes], bytes]] = field(default=None, compare=False, repr=False)

    @classmethod
    def stored(
        cls, topic: str, message_encoding: str, schema_name: str = "", schema_encoding: str = "", schema_data: bytes = b""
    ) -> "ChannelSpec":
        """A channel as a file declares it (no schema: empty name, encoding and data), with the
        ``to_wire`` that gives its messages back in their wire form."""
        to_wire = _accel_to_wire if (message_encoding, schema_encoding, schema_name) == ACCEL_PROTOBUF else None
        return cls(topic, message_encoding, schema_name, schema_encoding, schema_data, to_wire=to_wire)


def _accel_to_wire(data: bytes) -> bytes:
    """A recorded protobuf AccelChunk as the binary chunk; bytes that are not one are given back
    as they are (a reader then counts them undecodable, as for any bad chunk)."""
    try:
        return accel_protobuf.to_wire(data)
    except accel_chunk.ChunkDecodeError:
        return bytes(data)


@lru_cache(maxsize=None)
def _schema_file(name: str) -> bytes:
    return (Path(__file__).with_name("json") / f"{name}.schema.json").read_bytes()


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


# ----------------------------------------------------------------------------------------------
# Publish time: the sensor time of a message, in integer ns
#
# Of each kind: acceleration: its first sample; tach: its first covered sample; features, chart
# points and alarms: the end of their window (when the value became known). Other kinds have none
# and get the receive time: the status (several nodes publish on one status key, each with its own
# clock, so their wall_time_s would interleave out of order; the recorder's clock is one timebase),
# the state answer, foreign keys. A time that cannot be read, or does not fit an MCAP time (an
# unsigned 64-bit integer of ns), is none either.
#
# The sensor time of a JSON message is one or two of its fields. msgspec decodes just those (the
# other fields are skipped, not built: about 10x cheaper than json.loads on our messages) and gives
# json.loads's values for every payload it accepts that is ASCII (it does not check the UTF-8 of the
# strings it skips; json.loads does). Anything else, or anything it refuses (NaN, a missing or
# non-numeric field, ...), goes to json.loads, whose answer is then the one, as it always was
# (tests/test_record_fast.py holds the two equal). Each kind's reader is one function from payload
# to ns (round and range check written into each): the recorder calls it once per message.

NS_LIMIT = 1 << 64  # an MCAP time is an unsigned 64-bit integer
# What reading a sensor time may raise on a bad payload: it then has none.
SENSOR_TIME_ERRORS = (ValueError, KeyError, TypeError, ZeroDivisionError, OverflowError, RecursionError, struct.error)


class _WindowEnd(msgspec.Struct, gc=False):  # numbers only: nothing for the GC to track
    window_end_s: int | float


class _TachBlock(msgspec.Struct, gc=False):
    block_start_index: int | float
    sample_rate: int | float


_decode_window_end = msgspec.json.Decoder(_WindowEnd).decode
_decode_tach = msgspec.json.Decoder(_TachBlock).decode
_SENSOR_TIME_OFFSET = accel_chunk.HEADER_DTYPE.fields["sensor_time_s"][1]
# magic, sensor_time_s of an acceleration chunk header (HEADER_SIZE bytes)
_unpack_accel_time = struct.Struct(
    f"<4s{_SENSOR_TIME_OFFSET - 4}xd{accel_chunk.HEADER_SIZE - _SENSOR_TIME_OFFSET - 8}x"
).unpack_from
_ACCEL_MAGIC = accel_chunk.MAGIC


def _accel_ns(payload: bytes) -> int | None:
    # Only the magic and the time field of the header, in the documented layout (a full decode
    # costs more than the MCAP write of the message); struct.error for a payload shorter than it.
    try:
        magic, seconds = _unpack_accel_time(payload)
        if magic != _ACCEL_MAGIC:
            return None
        ns = round(seconds * 1e9)
    except SENSOR_TIME_ERRORS:
        return None
    return ns if 0 <= ns < NS_LIMIT else None


def _tach_ns(payload: bytes) -> int | None:
    try:
        block = None
        if payload.isascii():
            try:
                block = _decode_tach(payload)
            except msgspec.MsgspecError:
                pass
        if block is not None:
            seconds = block.block_start_index / block.sample_rate
        else:
            message = json.loads(payload)
            seconds = float(message["block_start_index"] / message["sample_rate"])
        ns = round(seconds * 1e9)
    except SENSOR_TIME_ERRORS:
        return None
    return ns if 0 <= ns < NS_LIMIT else None


def _window_end_ns(payload: bytes) -> int | None:
    try:
        end = None
        if payload.isascii():
            try:
                end = _decode_window_end(payload)
            except msgspec.MsgspecError:
                pass
        seconds = end.window_end_s if end is not None else float(json.loads(payload)["window_end_s"])
        ns = round(seconds * 1e9)
    except SENSOR_TIME_ERRORS:
        return None
    return ns if 0 <= ns < NS_LIMIT else None


# Message kind -> its messages' sensor time in integer ns (None: it has none, or it is unreadable).
SENSOR_TIME_NS: dict[str, Callable[[bytes], int | None]] = {
    "accel": _accel_ns,
    "tach": _tach_ns,
    "feature": _window_end_ns,
    "chart": _window_end_ns,
    "alarm": _window_end_ns,
}


def sensor_time_ns(kind: str | None, payload: bytes) -> int | None:
    """The sensor time of one message of ``kind`` in integer ns, or None if it has none or it
    cannot be read (then the recorder writes the receive time)."""
    ns_of = SENSOR_TIME_NS.get(kind)  # type: ignore[arg-type]
    return None if ns_of is None else ns_of(payload)
