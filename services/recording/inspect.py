"""What a recording holds (`gearmon inspect`; services/tools/inspect.py is the command):
:func:`summarize` reads it front to back into a :class:`RecordingSummary` (channels, counts, time
spans, the sample continuity of every acceleration channel, schemas, metadata, the sources of each
gearbox) and :func:`render` writes that as the text the command prints.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

from schemas import accel_chunk
from schemas.recording import SOURCE_METADATA_PREFIX, kind_of
from services.recording.continuity import IndexContinuity
from services.recording.reader import RecordingReader

MAX_GAPS_LISTED = 10


@dataclass
class ChannelSummary:
    topic: str
    message_encoding: str
    schema_name: str
    messages: int = 0
    bytes: int = 0
    first_log_ns: int | None = None
    last_log_ns: int | None = None
    # acceleration channels only
    samples: int = 0
    first_sample: int | None = None
    end_sample: int | None = None  # one past the last sample
    sample_rate: float | None = None
    gaps: int = 0
    missing_samples: int = 0
    overlaps: int = 0
    undecodable: int = 0
    gap_list: list[tuple[int, int]] = field(default_factory=list)  # (expected index, got index)


@dataclass
class RecordingSummary:
    path: str
    library: str
    complete: bool
    truncated: bool
    stop_reason: str | None
    messages: int
    first_log_ns: int | None
    last_log_ns: int | None
    channels: list[ChannelSummary]
    schemas: list[dict]
    metadata: dict[str, dict[str, str]]
    # gearbox -> every source record of it in file order, parsed (schemas/json/source.schema.json)
    sources: dict[str, list[dict]] = field(default_factory=dict)


def sources_of(records: list[tuple[str, dict[str, str]]]) -> dict[str, list[dict]]:
    """The sources of a recording's metadata records: gearbox -> the distinct Source documents in
    file order (a simulator restarted on the same gearbox is a new one). Unreadable ones are kept
    as {"unreadable": reason}."""
    out: dict[str, list[dict]] = {}
    for name, data in records:
        if not name.startswith(SOURCE_METADATA_PREFIX):
            continue
        try:
            source = json.loads(data["source"])
            if not isinstance(source, dict):
                raise ValueError("not a JSON object")
        except (KeyError, ValueError) as exc:
            source = {"unreadable": f"{type(exc).__name__}: {exc}"}
        kept = out.setdefault(name[len(SOURCE_METADATA_PREFIX):], [])
        if source not in kept:
            kept.append(source)
    return out


def summarize(path: str | Path) -> RecordingSummary:
    reader = RecordingReader(path)
    channels: dict[str, ChannelSummary] = {}
    continuity: dict[str, IndexContinuity] = {}
    for message in reader.messages():
        c = channels.get(message.topic)
        if c is None:
            spec = message.channel
            c = channels[message.topic] = ChannelSummary(spec.topic, spec.message_encoding, spec.schema_name)
        c.messages += 1
        c.bytes += len(message.data)
        c.first_log_ns = message.log_time if c.first_log_ns is None else min(c.first_log_ns, message.log_time)
        c.last_log_ns = message.log_time if c.last_log_ns is None else max(c.last_log_ns, message.log_time)
        if kind_of(message.topic) == "accel":
            _check_samples(c, continuity.setdefault(message.topic, IndexContinuity(MAX_GAPS_LISTED)), message.data)
    schemas = {}
    for spec in reader.channels.values():
        if spec.schema_name:
            schemas[spec.schema_name] = {
                "name": spec.schema_name, "encoding": spec.schema_encoding, "bytes": len(spec.schema_data)
            }
    firsts = [c.first_log_ns for c in channels.values() if c.first_log_ns is not None]
    lasts = [c.last_log_ns for c in channels.values() if c.last_log_ns is not None]
    return RecordingSummary(
        path=str(path),
        library=reader.library,
        complete=reader.complete,
        truncated=reader.truncated,
        stop_reason=reader.stop_reason,
        messages=sum(c.messages for c in channels.values()),
        first_log_ns=min(firsts) if firsts else None,
        last_log_ns=max(lasts) if lasts else None,
        channels=sorted(channels.values(), key=lambda c: c.topic),
        schemas=sorted(schemas.values(), key=lambda s: s["name"]),
        metadata=reader.metadata,
        sources=sources_of(reader.metadata_records),
    )


def _check_samples(c: ChannelSummary, continuity: IndexContinuity, payload: bytes) -> None:
    try:
        chunk = accel_chunk.decode(payload)
    except accel_chunk.ChunkDecodeError:
        c.undecodable += 1
        return
    n = chunk.samples.size
    if continuity.push(chunk.first_index, n) is not None:  # it lists the first MAX_GAPS_LISTED holes
        c.gap_list = [(hole.expected, hole.got) for hole in continuity.holes]
    c.gaps, c.missing_samples, c.overlaps = continuity.gaps, continuity.missing_samples, continuity.overlaps
    if c.first_sample is None:
        c.first_sample = chunk.first_index
    c.samples += n
    c.sample_rate = chunk.sample_rate
    c.end_sample = max(c.end_sample or 0, chunk.first_index + n)


def _utc(ns: int | None) -> str:
    if ns is None:
        return "-"
    return datetime.fromtimestamp(ns / 1e9, tz=timezone.utc).isoformat(timespec="milliseconds")


def render(s: RecordingSummary) -> str:
    state = "complete (summary and index)" if s.complete and not s.truncated else (
        f"truncated: {s.stop_reason}" if s.truncated else "no summary"
    )
    lines = [f"file      {s.path}", f"state     {state}", f"writer    {s.library or '-'}"]
    if s.truncated:  # what follows a cut or a damaged chunk is not read here; recover resynchronises
        lines.insert(2, f"          (read up to there; `gearmon recover {s.path} FIXED.mcap` keeps every intact chunk)")
    span = (s.last_log_ns - s.first_log_ns) / 1e9 if s.first_log_ns is not None else 0.0
    lines.append(f"messages  {s.messages} on {len(s.channels)} channels")
    lines.append(f"log time  {_utc(s.first_log_ns)} .. {_utc(s.last_log_ns)}  ({span:.3f} s)")
    lines.append("")
    width = max([len(c.topic) for c in s.channels] + [5])
    lines.append(f"{'topic':<{width}}  {'messages':>8}  {'bytes':>11}  {'span s':>8}  schema")
    for c in s.channels:
        cspan = (c.last_log_ns - c.first_log_ns) / 1e9 if c.first_log_ns is not None else 0.0
        lines.append(f"{c.topic:<{width}}  {c.messages:>8}  {c.bytes:>11}  {cspan:>8.3f}  {c.schema_name or '-'} ({c.message_encoding})")
    accel = [c for c in s.channels if c.sample_rate is not None or c.undecodable]
    if accel:
        lines += ["", "samples"]
        for c in accel:
            if c.sample_rate is None:
                lines.append(f"  {c.topic}: no decodable chunk ({c.undecodable} undecodable)")
                continue
            sensor = (c.end_sample - c.first_sample) / c.sample_rate
            lines.append(
                f"  {c.topic}: {c.samples} samples at {c.sample_rate:g} Hz, indices {c.first_sample}..{c.end_sample} "
                f"({sensor:.3f} s sensor time); gaps {c.gaps} ({c.missing_samples} samples missing), "
                f"overlaps {c.overlaps}, undecodable chunks {c.undecodable}"
            )
            for expected, got in c.gap_list:
                lines.append(f"    gap: expected sample {expected}, got {got} ({got - expected} missing)")
            if c.gaps > len(c.gap_list):
                lines.append(f"    ... {c.gaps - len(c.gap_list)} more gaps")
    lines += ["", "schemas"]
    lines += [f"  {sc['name']}  ({sc['encoding']}, {sc['bytes']} bytes)" for sc in s.schemas] or ["  -"]
    lines += ["", "sources"]
    for gearbox, sources in sorted(s.sources.items()):
        lines += [f"  {gearbox}: {_describe_source(source)}" for source in sources]
    if not s.sources:
        lines.append("  - (no source answered while recording)")
    lines += ["", "metadata"]
    for name, data in s.metadata.items():
        short = ", ".join(f"{k}={v if len(v) <= 40 else v[:37] + '...'}" for k, v in data.items())
        lines.append(f"  {name}: {short}")
    if not s.metadata:
        lines.append("  -")
    return "\n".join(lines) + "\n"


def _describe_source(source: dict) -> str:
    if "unreadable" in source:
        return f"unreadable source record ({source['unreadable']})"
    speed = source.get("speed")
    duration = source.get("duration_s")
    parameters = source.get("parameters") or {}
    shown = ", ".join(f"{k}={parameters[k]}" for k in ("z1", "z2", "shaft_hz", "motor_torque") if k in parameters)
    return (
        f"{source.get('role', '?')} {source.get('node', '?')} (gearmon {source.get('gearmon_version', '?')}): "
        f"crack {source.get('crack')} from {source.get('onset_s')} s, noise_var {source.get('noise_var')}, "
        f"seed {source.get('seed')}, dof {source.get('dof')}, {source.get('sample_rate')} Hz, "
        f"chunk {source.get('chunk')}, speed {'max' if speed is None else f'{speed:g}x'}, "
        f"duration {'until stopped' if duration is None else f'{duration:g} s'}; "
        f"{len(parameters)} model parameters ({shown}{', ...' if parameters else ''})"
    )
