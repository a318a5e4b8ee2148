"""The recorder and the recording format: channels and schemas, time-bounded flushing, truncation,
recovery, rotation, monitor-state metadata, and a real recorder process stopped with SIGINT and
killed with SIGKILL while a publisher is running (real Zenoh on 127.0.0.1, read back with the
independent mcap readers)."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import jsonschema
import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader

from schemas import accel_chunk, accel_protobuf, keys
from schemas.messages import Alarm, MonitorState, Tach
from schemas.recording import (
    ACCEL_PROTOBUF, MONITOR_METADATA_PREFIX, QUERY_ERROR_PREFIX, RECORDING_METADATA, channel_spec_for, sensor_time_ns,
)
from services.nodes.record import main as record_main
from services.recording.errors import RecordingError
from services.recording.reader import RecordingReader
from services.recording.recorder import Recorder
from services.recording.recover import recover
from services.recording.writer import Received, RecordingWriter
from services.settings.record import RecordConfig
from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from test_reliability_harness import Traffic, wait_for

FS = 30800.0
CHUNK = 308  # 10 ms


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def router():
    """A real Zenoh router in this process; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(zenoh_config(mode="router", listen=[endpoint])):
        yield endpoint


def accel_payload(k: int) -> bytes:
    samples = np.sin(np.arange(k * CHUNK, (k + 1) * CHUNK) * 2 * np.pi * 308 / FS)
    return accel_chunk.encode(k * CHUNK, FS, k * CHUNK / FS, samples)


def alarm_payload(window: int) -> bytes:
    return Alarm(
        gearbox="gb1", chart="ewma", feature="std", window_index=window,
        window_start_s=window * 2800 / FS, window_end_s=(window + 1) * 2800 / FS, statistic=0.09,
        cl=0.078, ucl=0.081, lcl=0.075, direction="above", transition="raised", severity="alarm",
    ).model_dump_json().encode()


def write_sample_recording(path: Path, n: int = 50, flush_every: int | None = None) -> list[bytes]:
    """A recording of n accel chunks and an alarm every 10th, log times 10 ms apart."""
    writer = RecordingWriter(path)
    payloads = []
    for k in range(n):
        for key, payload in [(keys.accel("gb1"), accel_payload(k))] + (
            [(keys.alarm("gb1"), alarm_payload(k))] if k % 10 == 0 else []
        ):
            t = 1_000_000_000 + k * 10_000_000
            writer.write(channel_spec_for(key), payload, log_time=t, publish_time=sensor_time_ns(key.split("/")[2], payload))
            payloads.append(payload)
        if flush_every and k % flush_every == flush_every - 1:
            writer.flush()
    writer.close()
    return payloads


def test_channels_carry_schemas_and_times(tmp_path):
    path = tmp_path / "r.mcap"
    payloads = write_sample_recording(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == {"gearmon/gb1/accel", "gearmon/gb1/alarm"}
        assert topics["gearmon/gb1/accel"].message_encoding == ACCEL_PROTOBUF[0]
        assert topics["gearmon/gb1/alarm"].message_encoding == "json"
        got = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                got.append(message.data)
                # Foxglove-friendly: each JSON message validates against its channel's schema.
                jsonschema.validate(json.loads(message.data), json.loads(schema.data))
                assert message.publish_time == round(json.loads(message.data)["window_end_s"] * 1e9)
            else:
                assert (schema.encoding, schema.name) == ACCEL_PROTOBUF[1:]
                assert schema.data == accel_protobuf.FILE_DESCRIPTOR_SET
                got.append(accel_protobuf.to_wire(message.data))
                header = accel_chunk.decode(got[-1])
                assert message.publish_time == round(header.sensor_time_s * 1e9)
        assert got == payloads
        assert summary.statistics.message_count == len(payloads)


def test_flush_is_bounded_in_time(tmp_path):
    """Nothing reaches the file before flush_interval has passed; everything does once it has."""
    path = tmp_path / "r.mcap"
    writer = RecordingWriter(path, flush_interval=1.0)
    writer.tick(100.0)
    for k in range(5):
        writer.write(channel_spec_for("gearmon/gb1/accel"), accel_payload(k), log_time=k, publish_time=k)
    writer.tick(100.9)
    assert sum(1 for _ in RecordingReader(path).messages()) == 0
    assert writer.tick(101.0)
    reader = RecordingReader(path)
    assert sum(1 for _ in reader.messages()) == 5 and reader.truncated and not reader.complete
    writer.close()


def test_every_cut_keeps_every_complete_chunk(tmp_path):
    """A file cut anywhere yields exactly the messages of the chunks that end before the cut."""
    path = tmp_path / "r.mcap"
    payloads = write_sample_recording(path, n=40, flush_every=5)
    # a flush every 5 chunks: 5 accel messages per chunk, plus the alarm of every 10th
    per_chunk = [sum(1 + (k % 10 == 0) for k in range(j, j + 5)) for j in range(0, 40, 5)]
    data = path.read_bytes()
    with open(path, "rb") as f:
        ends = [c.chunk_start_offset + c.chunk_length for c in make_reader(f).get_summary().chunk_indexes]
    assert len(ends) == len(per_chunk)
    cut_path = tmp_path / "cut.mcap"
    for cut in list(range(8, len(data), 331)) + [e for e in ends] + [e - 1 for e in ends]:
        cut_path.write_bytes(data[:cut])
        reader = RecordingReader(cut_path)
        got = [m.data for m in reader.messages()]
        assert reader.truncated and not reader.complete
        assert got == payloads[: sum(n for n, end in zip(per_chunk, ends) if end <= cut)]


def test_recover_makes_a_cut_file_indexed(tmp_path, capsys):
    path = tmp_path / "r.mcap"
    payloads = write_sample_recording(path, n=40, flush_every=7)
    data = path.read_bytes()
    broken, fixed = tmp_path / "broken.mcap", tmp_path / "fixed.mcap"
    broken.write_bytes(data[: len(data) * 2 // 3])
    with open(broken, "rb") as f, pytest.raises(Exception):
        list(make_reader(f).iter_messages())  # the indexed reader refuses it
    result = recover(broken, fixed)
    assert result.truncated and result.messages > 0
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        got = [accel_protobuf.to_wire(m.data) if c.message_encoding == "protobuf" else m.data
               for _, c, m in reader.iter_messages(log_time_order=False)]
        assert reader.get_summary().statistics.message_count == result.messages
        assert [m.name for m in reader.iter_metadata()] == []  # the sample file has none
    assert got == payloads[: len(got)]
    with pytest.raises(RecordingError, match="different file"):
        recover(fixed, fixed)


@pytest.mark.parametrize("rotation, files", [({"rotate_size": 0.02}, None), ({"rotate_time": 10.0}, 6)])
def test_rotation_splits_into_complete_files(tmp_path, rotation, files):
    config = RecordConfig(out=tmp_path / "run.mcap", **rotation)
    recorder = Recorder(config, metadata=lambda: {RECORDING_METADATA: {"keys": config.keys}})
    for k in range(60):  # one message a second
        recorder.write(Received(keys.accel("gb1"), accel_payload(k), "", k), now=float(k))
        recorder.tick(float(k))
    recorder.close()
    assert len(recorder.paths) > 2 and recorder.paths[0].name == "run-0000.mcap"
    assert files is None or len(recorder.paths) == files
    seen = []
    for path in recorder.paths:
        reader = RecordingReader(path)
        seen += [accel_chunk.decode(m.data).first_index for m in reader.messages()]
        assert reader.complete and not reader.truncated and RECORDING_METADATA in reader.metadata
    assert seen == [k * CHUNK for k in range(60)]


def test_unwritable_output_is_one_clear_line(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "services.cli", "record", "--out", str(tmp_path / "no" / "such" / "dir.mcap"),
         "--connect", f"tcp/127.0.0.1:{free_port()}", "--state-timeout", "0"],
        capture_output=True, text=True, timeout=30,
    )
    assert proc.returncode != 0
    assert proc.stderr.strip().count("\n") == 0 and "cannot write" in proc.stderr


def test_monitor_state_goes_into_metadata(router, tmp_path):
    """The recorder asks gearmon/*/state at start and end and keeps each monitor's baseline."""
    state = MonitorState(
        gearbox="gbq", node="monitor-test", phase="monitoring", baseline={"mu0": 0.07839, "sigma": 0.002845},
        monitor={"windows": 31},
    ).model_dump_json()
    with open_session(zenoh_config(connect=[router])) as session:
        queryable = session.declare_queryable(keys.state("gbq"), lambda q: q.reply(keys.state("gbq"), state))
        pub = session.declare_publisher(keys.alarm("gbq"))
        stop = threading.Event()
        config = RecordConfig(out=tmp_path / "m.mcap", connect=[router], state_timeout=1.0)
        done: list[Recorder] = []
        thread = threading.Thread(target=lambda: done.append(record_main(config, stop=stop)))
        thread.start()
        _wait_matching(pub)
        traffic = Traffic(session)
        pub.put(alarm_payload(3))
        assert traffic.recorder_has_all("gbq"), traffic.last("record")  # its status counts the alarm
        stop.set()
        thread.join(30)
        queryable.undeclare()
    reader = RecordingReader(config.out)
    messages = list(reader.messages())
    assert [m.data for m in messages] == [alarm_payload(3)]
    meta = reader.metadata[MONITOR_METADATA_PREFIX + "gbq"]
    assert json.loads(meta["baseline"]) == {"mu0": 0.07839, "sigma": 0.002845}
    assert MonitorState.model_validate_json(meta["monitor_state"]).phase == "monitoring"
    assert reader.metadata[RECORDING_METADATA]["gearmon_version"]
    # asked at the start and at the end
    assert [n for n, _ in reader.metadata_records].count(MONITOR_METADATA_PREFIX + "gbq") == 2


def test_a_failed_query_is_recorded_not_raised():
    """A state or source query that fails (here: on a session already closed) must not stop a
    recording: each failure becomes a metadata record saying what went wrong."""
    from services.nodes.record import queried_metadata

    session = zenoh.open(zenoh_config(mode="peer"))
    session.close()
    records = queried_metadata(session, timeout=0.5)
    assert sorted(records) == [QUERY_ERROR_PREFIX + "source", QUERY_ERROR_PREFIX + "state"]
    assert all(r["error"].startswith("ZError: ") for r in records.values())


def _wait_matching(publisher, timeout: float = 15.0) -> None:
    deadline = time.monotonic() + timeout
    while not publisher.matching_status.matching:
        if time.monotonic() > deadline:
            raise TimeoutError("no subscriber matched the publisher")
        time.sleep(0.02)


def _recorder(router: str, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "services.cli", "record", "--connect", router, "--out", str(out),
         "--state-timeout", "0", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def test_sigint_finishes_and_sigkill_loses_at_most_the_flush_interval(router, tmp_path):
    """Two recorders on the same real-time stream: SIGINT leaves a complete, indexed file with every
    message; SIGKILL leaves a file whose stream reading has every message up to about a flush
    interval before the kill, with no gap, and that `recover` turns into an indexed file."""
    flush = 0.5
    graceful, killed = tmp_path / "int.mcap", tmp_path / "kill.mcap"
    rec_int = _recorder(router, graceful, "--keys", "gearmon/gbk/**")
    rec_kill = _recorder(router, killed, "--keys", "gearmon/gbk/**", "--flush-interval", str(flush))
    try:
        with open_session(zenoh_config(connect=[router])) as session:
            pub = session.declare_publisher(
                keys.accel("gbk"), congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE,
            )
            tach = session.declare_publisher(keys.tach("gbk"))
            # both recorders subscribed: each declares its liveliness token once it is
            deadline = time.monotonic() + 30
            while len(list(session.liveliness().get("gearmon/node/record/*", timeout=1.0))) < 2:
                assert time.monotonic() < deadline, "the recorders did not come up"
                time.sleep(0.05)
            _wait_matching(pub)
            traffic = Traffic(session)
            start, k, killed_at = time.monotonic(), 0, None
            while time.monotonic() - start < 3.0:
                if killed_at is None and time.monotonic() - start > 2.2:
                    rec_kill.send_signal(signal.SIGKILL)
                    killed_at = k  # chunks 0..k-1 were published before the kill
                tach.put(Tach(gearbox="gbk", sample_rate=FS, block_start_index=k * CHUNK,
                              block_end_index=(k + 1) * CHUNK).model_dump_json())
                pub.put(accel_payload(k))
                k += 1
                time.sleep(max(0.0, start + k * CHUNK / FS - time.monotonic()))
            published = k
            rec_kill.wait(10)  # only rec_int's statuses from here on
            assert wait_for(lambda: (st := traffic.last("record", "gbk")) is not None
                            and st.counters["chunks"] == published, 30), traffic.last("record", "gbk")
            rec_int.send_signal(signal.SIGINT)
            assert rec_int.wait(30) == 0, rec_int.stderr.read()
            rec_kill.wait(10)
    finally:
        for p in (rec_int, rec_kill):
            if p.poll() is None:
                p.kill()
                p.wait()

    with open(graceful, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        accel = [m for _, c, m in reader.iter_messages(topics=[keys.accel("gbk")])]
    assert [accel_chunk.decode(accel_protobuf.to_wire(m.data)).first_index for m in accel] == [i * CHUNK for i in range(published)]

    reader = RecordingReader(killed)
    indices = [accel_chunk.decode(m.data).first_index for m in reader.messages() if m.topic == keys.accel("gbk")]
    assert not reader.complete
    assert indices == [i * CHUNK for i in range(len(indices))]  # a prefix: nothing missing inside
    lost_s = (killed_at - len(indices)) * CHUNK / FS
    print(f"SIGKILL after {killed_at} chunks: {len(indices)} on disk, {lost_s:.2f} s lost (flush interval {flush} s)")
    assert lost_s <= flush + 0.5, f"a kill lost {lost_s:.2f} s of data"
    fixed = tmp_path / "fixed.mcap"
    result = recover(killed, fixed)
    with open(fixed, "rb") as f:
        assert make_reader(f).get_summary().statistics.message_count == result.messages >= len(indices)


def test_phase_watch_notices_each_new_monitor_phase():
    from schemas.messages import NodeStatus
    from services.recording.recorder import PhaseWatch

    def status(gearbox, role, state):
        payload = NodeStatus(gearbox=gearbox, node=f"{role}-1", role=role, state=state, wall_time_s=0.0)
        return Received(keys.status(gearbox), payload.model_dump_json().encode(), "", 0)

    watch = PhaseWatch()

    def changed(item) -> str | None:
        """The gearbox whose monitor state the watch asks for because of ``item``."""
        return next((keys.gearbox_of(k) for k in watch.queries(item) if keys.topic_of(k) == "state"), None)

    seen = [changed(item) for item in [
        status("gb1", "monitor", "learning"), status("gb1", "monitor", "learning"), status("gb1", "sim", "running"),
        status("gb2", "monitor", "monitoring"), status("gb1", "monitor", "monitoring"),
        Received(keys.status("gb1"), b"not json", "", 0), Received(keys.alarm("gb1"), alarm_payload(1), "", 0),
    ]]
    assert seen == ["gb1", None, None, "gb2", "gb1", None, None]


def test_a_damaged_chunk_is_caught_by_its_crc(tmp_path):
    """A flipped byte inside a chunk: the chunks before it are read, the damaged one is refused."""
    path = tmp_path / "r.mcap"
    payloads = write_sample_recording(path, n=40, flush_every=10)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    data = bytearray(path.read_bytes())
    data[chunks[2].chunk_start_offset + chunks[2].chunk_length // 2] ^= 0xFF
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    reader = RecordingReader(damaged)
    got = [m.data for m in reader.messages()]
    per_chunk = 10 + 1  # 10 accel chunks and one alarm per flush
    assert got == payloads[: 2 * per_chunk]
    assert reader.truncated and "crc" in reader.stop_reason.lower()


def test_phase_watch_asks_at_most_its_budget_a_second_whatever_the_statuses_say():
    """Forged statuses that flip a monitor's state at every message: 20 queries a second at most,
    not one per message (a fuzzed stream had the recorder query thousands of times a minute)."""
    from schemas.messages import NodeStatus
    from services.recording.recorder import PhaseWatch

    clock = [0.0]
    watch = PhaseWatch(clock=lambda: clock[0])

    def flip(i: int) -> Received:
        payload = NodeStatus(gearbox=f"g{i % 7}", node="monitor-1", role="monitor",
                             state=("learning", "monitoring")[i % 2], wall_time_s=0.0)
        return Received(keys.status(f"g{i % 7}"), payload.model_dump_json().encode(), "", 0)

    asked = sum(len(watch.queries(flip(i))) for i in range(1000))
    assert asked == PhaseWatch.QUERIES_PER_S and watch.skipped == 1000 - asked
    clock[0] = 1.5  # a second later, the budget is back
    assert sum(len(watch.queries(flip(i))) for i in range(1000, 1100)) == PhaseWatch.QUERIES_PER_S
