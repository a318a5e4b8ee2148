"""The recorder's fast write path against the plain mcap Writer.

RecordingWriter packs Message records into a ChunkBuffer that stands in for the mcap Writer's
chunk builder, and reads publish times with msgspec. These tests hold it to the plain mcap
``Writer`` driven message by message with the publish times of a full ``json.loads``: the same
file, byte for byte (chunk boundaries by size and by flush, compression, empty channels, metadata,
out-of-order log times), the same messages and statistics through the indexed and the streaming
reader, through rotation, and after a real SIGKILL (streaming reader and ``gearmon recover``).
"""

from __future__ import annotations

import io
import json
import math
import pickle
import signal
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, strategies as st
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Message, Statistics
from mcap.writer import Writer

from schemas import accel_chunk, accel_protobuf, keys
from schemas.messages import Alarm, ChartPoint, FeatureSample, MonitorState, NodeStatus, Tach
from schemas.recording import PROFILE, channel_spec_for, kind_of, sensor_time_ns
from services.settings.record import RecordConfig
from services.recording.reader import RecordingReader
from services.recording.recorder import Recorder
from services.recording.writer import COMPRESSIONS, Received, RecordingWriter

ROOT = Path(__file__).resolve().parents[1]
FS = 30800.0
CHUNK = 308


def reference_sensor_time_ns(kind: str | None, payload: bytes) -> int | None:
    """The publish time as the recorder read it before msgspec: a full json.loads (and an MCAP
    time must fit an unsigned 64-bit integer, else there is none). A status has none: several
    nodes' clocks share its key, so it is recorded at its receive time."""
    try:
        if kind == "accel":
            if len(payload) < accel_chunk.HEADER_SIZE or payload[:4] != accel_chunk.MAGIC:
                return None
            seconds = struct.unpack_from("<d", payload, 24)[0]
        elif kind in ("tach", "feature", "chart", "alarm"):
            message = json.loads(payload)
            if kind == "tach":
                seconds = message["block_start_index"] / message["sample_rate"]
            else:
                seconds = message["window_end_s"]
        else:
            return None
        ns = round(float(seconds) * 1e9)
    except (ValueError, KeyError, TypeError, ZeroDivisionError, OverflowError, RecursionError):
        return None
    return ns if 0 <= ns < 1 << 64 else None


def traffic(gearboxes=("gb1", "gb2"), blocks: int = 120, seed: int = 0) -> list[Received]:
    """What a recorder receives from a few gearboxes: accel, tach, features, chart points, alarms,
    status, a monitor state answer and a foreign key; log times 1 ms apart with a few going back
    (a wall clock being stepped)."""
    rng = np.random.default_rng(seed)
    out: list[Received] = []
    t = 1_800_000_000_000_000_000
    for k in range(blocks):
        for gb in gearboxes:
            start = k * CHUNK
            x = rng.standard_normal(CHUNK) * 0.03
            items = [
                (keys.tach(gb), Tach(gearbox=gb, sample_rate=FS, block_start_index=start, block_end_index=start + CHUNK,
                                     pulse_indices=[start] if k % 5 == 0 else []).model_dump_json().encode()),
                (keys.accel(gb), accel_chunk.encode(start, FS, start / FS, x)),
            ]
            if k % 9 == 8:
                w = k // 9
                values = {"std": float(np.std(x)), "kurtosis": None if w % 3 == 0 else 3.1}
                items.append((keys.feature(gb), FeatureSample(
                    gearbox=gb, window_index=w, window_start_index=w * 2800, window_start_s=w * 2800 / FS,
                    window_end_s=(w + 1) * 2800 / FS, phase="monitoring", values=values).model_dump_json().encode()))
                for chart in ("shewhart", "ewma", "cusum"):
                    items.append((keys.chart(gb, chart), ChartPoint(
                        gearbox=gb, chart=chart, feature="std", window_index=w, window_start_s=w * 2800 / FS,
                        window_end_s=(w + 1) * 2800 / FS, x=0.03, statistic=0.031, cl=0.03, ucl=0.04, lcl=None,
                        out_of_control=False, extra={"window_end_s": 99.0} if chart == "cusum" else {},
                    ).model_dump_json().encode()))
            if k % 40 == 39:
                items.append((keys.alarm(gb), Alarm(
                    gearbox=gb, chart="ewma", feature="std", window_index=k, window_start_s=1.0, window_end_s=1.25,
                    statistic=0.09, cl=0.078, ucl=0.081, lcl=0.075, direction="above", transition="raised",
                    severity="alarm").model_dump_json().encode()))
            if k % 30 == 0:
                items.append((keys.status(gb), NodeStatus(
                    gearbox=gb, node="monitor-1", role="monitor", state="monitoring", counters={"chunks": k},
                    wall_time_s=t / 1e9).model_dump_json().encode()))
            for key, payload in items:
                t += 1_000_000 if k % 50 else -3_000_000  # now and then the clock steps back
                out.append(Received(key, payload, "", t))
        if k == 60:
            out.append(Received(keys.state("gb1"), MonitorState(gearbox="gb1", node="m", phase="monitoring", monitor={"windows": 3}).model_dump_json().encode(), "", t))
            out.append(Received("plant/other/thing", b"\x00\x01 not gearmon", "application/octet-stream", t))
    return out


class PlainRecording:
    """The same recording written message by message with mcap's own Writer, the way RecordingWriter
    registers schemas and channels (on first use) and flushes: the reference."""

    def __init__(self, stream, *, compression="none", chunk_size=1024 * 1024, library="gearmon"):
        self.stream = stream
        self.writer = Writer(stream, chunk_size=chunk_size, compression=COMPRESSIONS[compression])
        self.writer.start(profile=PROFILE, library=library)
        self.schemas: dict[tuple, int] = {}
        self.channels: dict[str, int] = {}

    def channel(self, key: str, encoding: str = "") -> int:
        if key not in self.channels:
            spec = channel_spec_for(key, encoding)
            schema_id = 0
            if spec.schema_encoding or spec.schema_name:
                schema = (spec.schema_name, spec.schema_encoding, spec.schema_data)
                if schema not in self.schemas:
                    self.schemas[schema] = self.writer.register_schema(
                        name=spec.schema_name, encoding=spec.schema_encoding, data=spec.schema_data)
                schema_id = self.schemas[schema]
            self.channels[key] = self.writer.register_channel(
                topic=spec.topic, message_encoding=spec.message_encoding, schema_id=schema_id)
        return self.channels[key]

    def write(self, item: Received) -> None:
        publish = reference_sensor_time_ns(kind_of(item.key), item.payload)
        self.writer.add_message(channel_id=self.channel(item.key, item.encoding), log_time=item.log_time,
                                data=stored(item), publish_time=item.log_time if publish is None else publish)


def stored(item: Received) -> bytes:
    """The message as the file holds it: the acceleration as its protobuf form."""
    return accel_protobuf.from_wire(item.payload) if kind_of(item.key) == "accel" else item.payload


def read_indexed(path: Path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        messages = [(c.topic, m.log_time, m.publish_time, m.sequence, m.data)
                    for _, c, m in reader.iter_messages(log_time_order=False)]
    return summary, messages


def read_streaming(path: Path):
    channels, messages, statistics = {}, [], None
    with open(path, "rb") as f:
        for record in StreamReader(f, validate_crcs=True).records:
            if isinstance(record, Message):
                messages.append((channels[record.channel_id], record.log_time, record.publish_time, record.sequence, record.data))
            elif type(record).__name__ == "Channel":
                channels[record.id] = record.topic
            elif isinstance(record, Statistics):
                statistics = record
    return statistics, messages


def expected(items: list[Received], wire: bool = False):
    """The messages as the file holds them, or (``wire``) as RecordingReader gives them back."""
    out = []
    for item in items:
        publish = reference_sensor_time_ns(kind_of(item.key), item.payload)
        out.append((item.key, item.log_time, item.log_time if publish is None else publish, 0,
                    item.payload if wire else stored(item)))
    return out


def check_statistics(statistics: Statistics, summary_channels: dict, messages) -> None:
    counts: dict[str, int] = {}
    for topic, *_ in messages:
        counts[topic] = counts.get(topic, 0) + 1
    assert statistics.message_count == len(messages)
    by_topic = {summary_channels[cid].topic: n for cid, n in statistics.channel_message_counts.items()}
    assert by_topic == counts
    assert statistics.message_start_time == min(m[1] for m in messages)
    assert statistics.message_end_time == max(m[1] for m in messages)


@pytest.mark.parametrize("compression", sorted(COMPRESSIONS))
@pytest.mark.parametrize("chunk_size", [6000, 1024 * 1024])
def test_same_file_as_the_plain_mcap_writer(tmp_path, compression, chunk_size):
    """Byte for byte: chunks closed on size and on flush, an empty channel, metadata between
    chunks, batches of every size, both of RecordingWriter's entries (write_received, write)."""
    items = traffic()
    plain = PlainRecording(io.BytesIO(), compression=compression, chunk_size=chunk_size)
    fast = RecordingWriter(tmp_path / "fast.mcap", compression=compression, chunk_size=chunk_size)
    assert fast.packed
    fast.add_metadata("gearmon.recording", {"keys": "gearmon/**"})
    plain.writer.add_metadata("gearmon.recording", {"keys": "gearmon/**"})
    fast.channel(channel_spec_for(keys.alarm("gb9")))  # a channel that never gets a message
    plain.channel(keys.alarm("gb9"))
    at, batch, want = 0, 1, []
    while at < len(items):
        run = items[at:at + batch]
        done = 0
        while done < len(run):
            done += fast.write_received(run, done)
        for item in run:
            plain.write(item)
        want += expected(run)
        at += batch
        batch = batch * 3 % 97 + 1  # 1, 4, 13, 40, 24, ...
        if at % 5 == 0:  # a time-bound flush
            fast.flush()
            plain.writer.flush()
        if at % 7 == 0:  # RecordingWriter.write, as recover uses it
            item = items[at % len(items)]
            spec = channel_spec_for(item.key, item.encoding)
            fast.write(spec, item.payload, log_time=item.log_time, publish_time=12345)
            plain.writer.add_message(channel_id=plain.channel(item.key, item.encoding), log_time=item.log_time,
                                     data=item.payload, publish_time=12345)
            want.append((item.key, item.log_time, 12345, 0, item.payload))
        if at % 11 == 0:
            fast.add_metadata(f"gearmon.monitor_state/gb{at}", {"phase": "monitoring"})
            plain.writer.add_metadata(f"gearmon.monitor_state/gb{at}", {"phase": "monitoring"})
    fast.close()
    plain.writer.finish()
    data = (tmp_path / "fast.mcap").read_bytes()
    assert data == plain.stream.getvalue()
    summary, messages = read_indexed(tmp_path / "fast.mcap")
    assert len(summary.chunk_indexes) > (20 if chunk_size < 10000 else 2)
    assert summary.statistics.chunk_count == len(summary.chunk_indexes)
    assert summary.statistics.channel_count == len(summary.channels)
    assert messages == want
    check_statistics(summary.statistics, summary.channels, messages)
    assert read_streaming(tmp_path / "fast.mcap")[1] == messages


def test_the_unpacked_path_writes_the_same_bytes(tmp_path):
    """packed=False (mcap's own add_message, used when the writer is not built as ChunkBuffer
    expects) and the packed path write the same file."""
    items = traffic(blocks=40)
    paths = []
    for packed in (True, False):
        path = tmp_path / f"{packed}.mcap"
        writer = RecordingWriter(path, chunk_size=5000, packed=packed)
        assert writer.packed is packed
        for i in range(0, len(items), 17):
            done = 0
            while done < len(items[i:i + 17]):
                done += writer.write_received(items[i:i + 17], done)
            writer.tick(i * 0.01)
        writer.close()
        paths.append(path)
    assert paths[0].read_bytes() == paths[1].read_bytes()
    summary, messages = read_indexed(paths[0])
    assert messages == expected(items)
    check_statistics(summary.statistics, summary.channels, messages)


def test_recorder_messages_times_and_statistics(tmp_path):
    """Recorder.write_many: every message, its exact log time and the full-parse publish time,
    through both readers; statistics counted per channel, with the clock going back now and then."""
    items = traffic(blocks=200)
    recorder = Recorder(RecordConfig(out=tmp_path / "r.mcap", chunk_size=20000))
    for i in range(0, len(items), 50):
        recorder.write_many(items[i:i + 50], now=i * 0.001)
        recorder.tick(i * 0.001)
    recorder.close()
    summary, messages = read_indexed(tmp_path / "r.mcap")
    assert messages == expected(items)
    check_statistics(summary.statistics, summary.channels, messages)
    statistics, streamed = read_streaming(tmp_path / "r.mcap")
    assert streamed == messages and statistics == summary.statistics
    # every message of the gearmon kinds has its sensor time, not the receive time; a status its
    # receive time (one timebase for the several nodes on its key)
    assert all(m[2] != m[1] for m in messages if kind_of(m[0]) not in (None, "state", "status"))
    assert all(m[2] == m[1] for m in messages if kind_of(m[0]) == "status")
    assert recorder.message_count == len(items)
    assert recorder.bytes_received == sum(len(i.payload) for i in items)


@pytest.mark.parametrize("rotation", [{"rotate_size": 0.03}, {"rotate_time": 5.0}])
def test_rotation_keeps_every_message_once(tmp_path, rotation):
    items = traffic(blocks=150)
    config = RecordConfig(out=tmp_path / "run.mcap", chunk_size=8000, **rotation)
    recorder = Recorder(config, metadata=lambda: {"gearmon.recording": {"keys": config.keys}})
    for i in range(0, len(items), 25):
        recorder.write_many(items[i:i + 25], now=i * 0.05)
        recorder.tick(i * 0.05)
    recorder.close()
    assert len(recorder.paths) > 3
    seen = []
    for path in recorder.paths:
        summary, messages = read_indexed(path)
        check_statistics(summary.statistics, summary.channels, messages)
        assert read_streaming(path)[1] == messages
        reader = RecordingReader(path)
        list(reader.messages())
        assert reader.complete and "gearmon.recording" in reader.metadata
        if "rotate_size" in rotation:
            # a file ends with the first chunk that takes its data past the size
            limit = rotation["rotate_size"] * 1e6
            ends = [c.chunk_start_offset + c.chunk_length + c.message_index_length for c in summary.chunk_indexes]
            assert all(end < limit for end in ends[:-1])
            assert path == recorder.paths[-1] or ends[-1] >= limit
        seen += messages
    assert seen == expected(items)


KILLED_CHILD = r"""
import pickle, sys, time
from services.settings.record import RecordConfig
from services.recording.recorder import Recorder
items = pickle.load(open(sys.argv[1], "rb"))
recorder = Recorder(RecordConfig(out=sys.argv[2], flush_interval=1.0))
clock = 0.0
for i in range(0, len(items), 40):
    recorder.write_many(items[i:i + 40], clock)
    recorder.tick(clock)
    clock += 0.3
writer = recorder.writer(clock)
print(writer.message_count - writer.pending, flush=True)  # messages in complete chunks on disk
time.sleep(60)
"""


def test_sigkill_leaves_every_flushed_message(tmp_path):
    """A recorder process killed with SIGKILL: the streaming reader reads every message of its
    flushed chunks, the same ones the plain mcap writer would have put there, and `gearmon
    recover` makes an indexed file of them with the right statistics."""
    items = traffic(blocks=150)
    (tmp_path / "items.pkl").write_bytes(pickle.dumps(items))
    killed = tmp_path / "killed.mcap"
    child = subprocess.Popen([sys.executable, "-c", KILLED_CHILD, str(tmp_path / "items.pkl"), str(killed)],
                             cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        on_disk = int(child.stdout.readline())
        child.send_signal(signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
    assert 0 < on_disk < len(items)
    reader = RecordingReader(killed)
    got = [(m.topic, m.log_time, m.publish_time, m.sequence, m.data) for m in reader.messages()]
    assert reader.truncated and not reader.complete
    assert got == expected(items, wire=True)[:on_disk]
    fixed = tmp_path / "fixed.mcap"
    proc = subprocess.run([sys.executable, "-m", "services.cli", "recover", str(killed), str(fixed)],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    summary, messages = read_indexed(fixed)
    assert messages == expected(items)[:on_disk]  # as stored, the acceleration as protobuf
    check_statistics(summary.statistics, summary.channels, messages)


# --- publish times: msgspec where it is the same, json.loads otherwise --------------------------------

finite = st.floats(allow_nan=False, allow_infinity=False)
numbers = st.one_of(st.integers(-(2**70), 2**70), st.floats(), finite.map(lambda x: x * 1e-9))
text = st.text(max_size=12)
json_values = st.recursive(
    st.none() | st.booleans() | numbers | text,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(text, inner, max_size=3), max_leaves=8)
FIELDS = {"tach": ["block_start_index", "sample_rate"], "feature": ["window_end_s"], "chart": ["window_end_s"],
          "alarm": ["window_end_s"], "status": ["wall_time_s"]}


@st.composite
def json_payloads(draw):
    """A JSON object with (or without) the fields the kind's publish time needs, placed anywhere,
    nested, duplicated, of any type; dumped in any of a few styles; sometimes damaged."""
    kind = draw(st.sampled_from(sorted(FIELDS)))
    members = draw(st.lists(st.tuples(text, json_values), max_size=4))
    for name in FIELDS[kind]:
        for _ in range(draw(st.integers(0, 2))):
            value = draw(st.one_of(numbers, json_values, st.just(30800.0), st.just(0)))
            where = draw(st.integers(0, len(members)))
            if draw(st.booleans()) or not members:
                members.insert(where, (name, value))
            else:  # nested one level down
                members.insert(where, ("extra", {name: value}))
    body = "{" + ",".join(f"{json.dumps(k)}{draw(st.sampled_from([':', ': ', ' : ']))}{json.dumps(v, ensure_ascii=draw(st.booleans()))}"
                          for k, v in members) + "}"
    payload = body.encode()
    damage = draw(st.sampled_from(["none", "none", "cut", "byte", "prefix", "latin1"]))
    if damage == "cut" and payload:
        payload = payload[: draw(st.integers(0, len(payload) - 1))]
    elif damage == "byte" and payload:
        at = draw(st.integers(0, len(payload) - 1))
        payload = payload[:at] + bytes([draw(st.integers(0, 255))]) + payload[at + 1:]
    elif damage == "prefix":
        payload = draw(st.sampled_from([b"\xef\xbb\xbf", b" ", b"[", b"\n"])) + payload
    elif damage == "latin1":
        payload = body.encode("latin-1", "replace")
    return kind, payload


@given(json_payloads())
def test_publish_time_of_any_json_is_the_full_parse(case):
    kind, payload = case
    assert sensor_time_ns(kind, payload) == reference_sensor_time_ns(kind, payload)


@given(st.sampled_from(["feature", "chart", "alarm", "status"]), st.one_of(finite, st.integers(0, 2**66)),
       st.sampled_from(["gb1", "a.b-c_9"]), text)
def test_publish_time_of_schema_messages(kind, seconds, gearbox, name):
    """Every message the schemas produce, with any time in it and any text in its free fields."""
    common = dict(gearbox=gearbox, window_index=3, window_start_s=0.0, window_end_s=seconds)
    message = {
        "feature": lambda: FeatureSample(window_start_index=0, phase="learning", values={name: seconds}, **common),
        "chart": lambda: ChartPoint(chart=name, feature=name, x=1.0, statistic=1.0, cl=0.0, ucl=1.0, lcl=None,
                                    out_of_control=True, direction="above", extra={name: {"window_end_s": 1}}, **common),
        "alarm": lambda: Alarm(chart=name, feature=name, statistic=1.0, cl=0.0, ucl=1.0, lcl=-1.0, direction="below",
                               transition="cleared", severity="warning", **common),
        "status": lambda: NodeStatus(gearbox=gearbox, node=name, role="sim", state="running", faults=[name],
                                     counters={"wall_time_s": 1}, wall_time_s=seconds),
    }[kind]()
    payload = message.model_dump_json().encode()
    assert sensor_time_ns(kind, payload) == reference_sensor_time_ns(kind, payload)
    if kind == "status":
        assert sensor_time_ns(kind, payload) is None  # recorded at its receive time
    elif math.isfinite(float(seconds)) and 0 <= round(float(seconds) * 1e9) < 2**64:
        assert sensor_time_ns(kind, payload) == round(float(seconds) * 1e9)


@given(st.integers(0, 2**62), st.floats(min_value=1.0, max_value=1e6), st.lists(st.integers(0, 2**40), max_size=4))
def test_publish_time_of_tach(start, rate, pulses):
    payload = Tach(gearbox="gb1", sample_rate=rate, block_start_index=start, block_end_index=start + 1,
                   pulse_indices=pulses).model_dump_json().encode()
    ns = round(start / rate * 1e9)
    assert sensor_time_ns("tach", payload) == reference_sensor_time_ns("tach", payload) == (ns if ns < 2**64 else None)


@given(st.floats(), st.binary(max_size=60), st.integers(0, 60))
def test_publish_time_of_accel(seconds, tail, cut):
    payload = accel_chunk.encode(7, FS, 0.0, np.zeros(3))
    payload = payload[:24] + struct.pack("<d", seconds) + payload[32:]
    for p in (payload, payload[:cut], tail, accel_chunk.MAGIC + tail):
        assert sensor_time_ns("accel", p) == reference_sensor_time_ns("accel", p)


def test_a_bad_time_is_the_receive_time_not_a_crash(tmp_path):
    """Negative, NaN, huge, or unreadable sensor times: the message is written with its receive
    time (an MCAP time is unsigned; before, a negative one stopped the writer with struct.error)."""
    writer = RecordingWriter(tmp_path / "bad.mcap")
    bad = [
        Received(keys.accel("gb1"), accel_chunk.encode(0, FS, -1.0, np.zeros(3)), "", 10),
        Received(keys.accel("gb1"), accel_chunk.encode(0, FS, float("nan"), np.zeros(3)), "", 11),
        Received(keys.alarm("gb1"), b'{"window_end_s": 1e300}', "", 12),
        Received(keys.alarm("gb1"), b'{"window_end_s": -5}', "", 13),
        Received(keys.tach("gb1"), b'{"block_start_index": 5, "sample_rate": 0}', "", 14),
        Received(keys.status("gb1"), b"\xff\xfe not json", "", 15),
        Received(keys.feature("gb1"), b"", "", 16),
    ]
    assert writer.write_received(bad) == len(bad)
    writer.close()
    _, messages = read_indexed(tmp_path / "bad.mcap")
    assert [(m[1], m[2]) for m in messages] == [(i.log_time, i.log_time) for i in bad]
