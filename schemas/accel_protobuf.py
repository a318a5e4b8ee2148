"""The acceleration chunk as a recording stores it: a protobuf message with packed float32 samples.

On Zenoh an acceleration chunk travels in the binary layout of :mod:`schemas.accel_chunk` (48-byte
header, then float32 samples), which no tool outside gearmon knows. A recording stores the same
chunk as the protobuf message below, with its FileDescriptorSet as the channel's schema
(MCAP's well-known ``protobuf`` encodings), so that Foxglove, Lichtblick, the ``mcap`` CLI and any
protobuf library decode it and plot ``samples``::

    syntax = "proto3";
    package gearmon;
    message AccelChunk {
      uint32 schema_version = 1;  // 1
      fixed64 first_index = 2;    // sample index of samples[0], counted from the stream start
      double sample_rate = 3;     // Hz
      double sensor_time_s = 4;   // sensor time of samples[0], s from the stream start
      string units = 5;           // e.g. "m/s^2"
      repeated float samples = 6; // packed: little-endian float32, the chunk's samples as they came
      bytes undecodable = 7;      // set alone for a payload that is not a valid chunk, kept as it came
    }

Both forms hold the same numbers in the same little-endian IEEE layout, so converting is slicing
bytes, never a float conversion: :func:`from_wire` and :func:`to_wire` give back the very bytes
they were given (a test holds the round trip exact), and a payload that is not a valid chunk is
kept whole in ``undecodable``, so a replay republishes exactly what was received.

The FileDescriptorSet is written here by hand (the few fields of descriptor.proto it needs), so
writing and reading recordings needs no protobuf library; tests decode it and the messages with the
``protobuf`` package.
"""

from __future__ import annotations

import math
import struct

from schemas.accel_chunk import HEADER_SIZE, HEADER_STRUCT, MAGIC, ChunkDecodeError
from schemas.messages import SCHEMA_VERSION

PACKAGE = "gearmon"
MESSAGE = "AccelChunk"
SCHEMA_NAME = f"{PACKAGE}.{MESSAGE}"  # what a protobuf reader looks the type up by
FILE_NAME = "gearmon/accel_chunk.proto"

# field name, number, descriptor.proto type (TYPE_*), repeated
_DOUBLE, _FLOAT, _FIXED64, _STRING, _BYTES, _UINT32 = 1, 2, 6, 9, 12, 13
FIELDS = (
    ("schema_version", 1, _UINT32, False),
    ("first_index", 2, _FIXED64, False),
    ("sample_rate", 3, _DOUBLE, False),
    ("sensor_time_s", 4, _DOUBLE, False),
    ("units", 5, _STRING, False),
    ("samples", 6, _FLOAT, True),
    ("undecodable", 7, _BYTES, False),
)


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def _len_field(number: int, data: bytes) -> bytes:
    return _varint(number << 3 | 2) + _varint(len(data)) + data


def _int_field(number: int, value: int) -> bytes:
    return _varint(number << 3) + _varint(value)


def _file_descriptor_set() -> bytes:
    """google.protobuf.FileDescriptorSet with the one file that defines gearmon.AccelChunk."""
    fields = b""
    for name, number, kind, repeated in FIELDS:
        field = (
            _len_field(1, name.encode())          # name
            + _int_field(3, number)               # number
            + _int_field(4, 3 if repeated else 1)  # label: LABEL_REPEATED or LABEL_OPTIONAL
            + _int_field(5, kind)                 # type
        )
        if repeated:
            field += _len_field(8, _int_field(2, 1))  # options { packed: true }
        fields += _len_field(2, field)
    message = _len_field(1, MESSAGE.encode()) + fields
    file = (
        _len_field(1, FILE_NAME.encode())
        + _len_field(2, PACKAGE.encode())
        + _len_field(4, message)
        + _len_field(12, b"proto3")
    )
    return _len_field(1, file)


FILE_DESCRIPTOR_SET = _file_descriptor_set()

_VERSION = _int_field(1, SCHEMA_VERSION)
_TAG_FIRST_INDEX, _TAG_RATE, _TAG_TIME = b"\x11", b"\x19", b"\x21"  # fixed64 / double fields 2, 3, 4
_TAG_UNITS, _TAG_SAMPLES, _TAG_UNDECODABLE = b"\x2a", b"\x32", b"\x3a"
_unpack_header = HEADER_STRUCT.unpack_from


def from_wire(payload: bytes) -> bytes:
    """The protobuf AccelChunk of a payload received on ``gearmon/<gearbox>/accel``. A valid chunk
    (what :func:`schemas.accel_chunk.decode` accepts, with the 48-byte header of version 1) becomes
    its fields; anything else is kept whole in ``undecodable``."""
    try:
        magic, version, header_size, first_index, rate, _, n, units = _unpack_header(payload)
    except struct.error:
        return _TAG_UNDECODABLE + _varint(len(payload)) + payload
    units = units.rstrip(b"\0")
    if (
        magic != MAGIC or version != SCHEMA_VERSION or header_size != HEADER_SIZE
        or len(payload) != HEADER_SIZE + 4 * n or first_index < 0 or not rate > 0
        or not math.isfinite(rate) or not units.isascii()
    ):
        return _TAG_UNDECODABLE + _varint(len(payload)) + payload
    return b"".join((
        _VERSION,
        _TAG_FIRST_INDEX, payload[8:16],  # the header's <i8, >= 0: the same bytes as a fixed64
        _TAG_RATE, payload[16:24],
        _TAG_TIME, payload[24:32],
        _TAG_UNITS, _varint(len(units)), units,
        _TAG_SAMPLES, _varint(4 * n), payload[HEADER_SIZE:],
    ))


def _read_varint(data: bytes, pos: int) -> tuple[int, int]:
    value = shift = 0
    while True:
        if pos >= len(data) or shift > 63:
            raise ChunkDecodeError("protobuf AccelChunk: a varint runs past the end")
        byte = data[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, pos
        shift += 7


def fields_of(data: bytes) -> dict[int, bytes | int]:
    """The fields of a protobuf AccelChunk by number: varints as int, fixed64 and length-delimited
    fields as their bytes (the last occurrence wins, as protobuf merges scalars). Fields of other
    numbers are skipped, as a protobuf reader does."""
    out: dict[int, bytes | int] = {}
    pos, end = 0, len(data)
    while pos < end:
        key, pos = _read_varint(data, pos)
        number, wire = key >> 3, key & 7
        if wire == 0:
            out[number], pos = _read_varint(data, pos)
        elif wire == 1:
            out[number], pos = data[pos:pos + 8], pos + 8
        elif wire == 2:
            size, pos = _read_varint(data, pos)
            out[number], pos = data[pos:pos + size], pos + size
        elif wire == 5:
            out[number], pos = data[pos:pos + 4], pos + 4
        else:
            raise ChunkDecodeError(f"protobuf AccelChunk: unsupported wire type {wire}")
        if pos > end:
            raise ChunkDecodeError("protobuf AccelChunk: a field runs past the end")
    return out


def to_wire(data: bytes) -> bytes:
    """The payload as it travelled on Zenoh (schemas/accel_chunk.md) of a recorded protobuf
    AccelChunk: the inverse of :func:`from_wire`. Raises ChunkDecodeError for bytes that are not one."""
    fields = fields_of(bytes(data))
    if 7 in fields:
        return bytes(fields[7])  # type: ignore[arg-type]
    samples = fields.get(6, b"")
    units = fields.get(5, b"")
    first, rate, time = (fields.get(n, b"\0" * 8) for n in (2, 3, 4))
    if (
        not all(isinstance(v, bytes) and len(v) == 8 for v in (first, rate, time))
        or not isinstance(samples, bytes) or len(samples) % 4
        or not isinstance(units, bytes) or len(units) > 12
    ):
        raise ChunkDecodeError("protobuf AccelChunk: fields of the wrong type or size")
    version = fields.get(1, 0)
    if version != SCHEMA_VERSION:
        raise ChunkDecodeError(f"protobuf AccelChunk: unsupported schema_version {version}")
    return b"".join((
        MAGIC, struct.pack("<HH", version, HEADER_SIZE), first, rate, time,
        struct.pack("<I", len(samples) // 4), units.ljust(12, b"\0"), samples,
    ))
