"""gearmon recover past damage in the middle of a file: a chunk whose CRC fails, garbage over a
chunk's framing, a chunk's bytes removed, the chunk holding the channel definitions lost. The
damaged range is skipped and reported, every later intact chunk is kept, and the result reads
back with the mcap indexed reader.

The files are written by services.recording.writer.RecordingWriter, as the recorder writes them (channels
registered on first use, chunks closed by flushes), with noise-like float32 acceleration."""

from __future__ import annotations

import time

import numpy as np
import pytest
from mcap.reader import make_reader

from schemas import accel_chunk, accel_protobuf, keys
from schemas.recording import channel_spec_for, sensor_time_ns
from services.recording.recover import recover
from services.recording.writer import RecordingWriter

FS = 30800.0
CHUNK = 308
PER_FLUSH = 20  # accel messages per MCAP chunk
FLUSHES = 12


def write_recording(path, compression="none", finish=True) -> tuple[list[list[bytes]], dict]:
    """FLUSHES MCAP chunks of PER_FLUSH accel messages (plus a status in each), a metadata record
    after chunk 6. Returns the payloads chunk by chunk and the chunk offsets (from the summary).
    ``finish=False`` leaves the file as a killed recorder does: no summary, no footer."""
    rng = np.random.default_rng(3)
    per_chunk: list[list[bytes]] = []
    with open(path, "wb") as f:
        writer = RecordingWriter(f, compression=compression)
        for c in range(FLUSHES):
            payloads = []
            for j in range(PER_FLUSH):
                k = c * PER_FLUSH + j
                messages = [(keys.accel("gb1"), accel_chunk.encode(k * CHUNK, FS, k * CHUNK / FS, rng.normal(0, 0.08, CHUNK)))]
                if j == 0:
                    messages.append((keys.status("gb1"), b'{"wall_time_s": %d}' % c))
                for key, payload in messages:
                    writer.write(channel_spec_for(key), payload, log_time=10**18 + k * 10**7,
                                 publish_time=sensor_time_ns(keys.topic_of(key), payload) or 0)
                    payloads.append(payload)
            writer.flush()
            if c == 6:
                writer.add_metadata("gearmon.test/mid", {"after_chunk": "6"})
            per_chunk.append(payloads)
        if finish:
            writer.close()
        else:
            f.flush()
    offsets = {}
    if finish:
        with open(path, "rb") as f:
            offsets = {i: (ci.chunk_start_offset, ci.chunk_length, ci.message_index_length)
                       for i, ci in enumerate(make_reader(f).get_summary().chunk_indexes)}
    return per_chunk, offsets


def read_indexed(path) -> list[bytes]:
    """Every message with mcap's indexed reader, in its wire form (the acceleration is stored as protobuf)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        got = [accel_protobuf.to_wire(m.data) if c.message_encoding == "protobuf" else m.data
               for _, c, m in reader.iter_messages(log_time_order=False)]
        assert summary.statistics.message_count == len(got)
        return got


def flat(chunks: list[list[bytes]]) -> list[bytes]:
    return [p for chunk in chunks for p in chunk]


@pytest.mark.parametrize("compression", ["none", "zstd", "lz4"])
def test_a_chunk_with_a_bad_crc_is_skipped_its_messages_counted_and_every_later_chunk_kept(tmp_path, compression):
    path, fixed = tmp_path / "r.mcap", tmp_path / "fixed.mcap"
    chunks, offsets = write_recording(path, compression)
    start, length, index_length = offsets[4]
    data = bytearray(path.read_bytes())
    data[start + length - 200:start + length - 100] = bytes(100)  # 100 bytes zeroed inside chunk 4's data
    path.write_bytes(bytes(data))
    # inspect reads up to the damage whatever the compression (a broken zstd or lz4 block raises its
    # library's own error), and says what recover can do
    from services.recording.inspect import render, summarize

    summary = summarize(path)
    assert summary.truncated and summary.messages == len(flat(chunks[:4]))
    assert f"gearmon recover {path} FIXED.mcap" in render(summary)
    result = recover(path, fixed)
    assert read_indexed(fixed) == flat(chunks[:4] + chunks[5:])
    assert len(result.damaged) == 1 and not result.truncated
    d = result.damaged[0]
    # The chunk and its message index records; its messages counted from that index.
    assert (d.start, d.end) == (start, start + length + index_length)
    assert d.counted and d.lost_messages == len(chunks[4])
    assert d.log_time_ns == (10**18 + 4 * PER_FLUSH * 10**7, 10**18 + (5 * PER_FLUSH - 1) * 10**7)
    assert "chunk" in d.reason and result.messages == len(flat(chunks)) - len(chunks[4])
    with open(fixed, "rb") as f:  # the metadata after the damage is kept
        assert [m.name for m in make_reader(f).iter_metadata()] == ["gearmon.test/mid"]


def test_garbage_over_a_chunks_framing_is_skipped_to_the_next_good_chunk_in_a_killed_file(tmp_path, capsys):
    from services.cli import main

    complete = tmp_path / "complete.mcap"
    chunks, offsets = write_recording(complete)
    killed, fixed = tmp_path / "killed.mcap", tmp_path / "fixed.mcap"
    write_recording(killed, finish=False)
    assert killed.read_bytes() == complete.read_bytes()[:len(killed.read_bytes())]  # same bytes, no summary
    start, length, index_length = offsets[7]
    data = bytearray(killed.read_bytes())
    data[start:start + 64] = np.random.default_rng(0).integers(0, 256, 64, dtype=np.uint8).tobytes()
    killed.write_bytes(bytes(data))
    assert main(["recover", str(killed), str(fixed)]) == 0
    out = capsys.readouterr().out
    assert read_indexed(fixed) == flat(chunks[:7] + chunks[8:])
    # the range skipped: from the garbage to the next chunk (chunk 7's record and its message indexes)
    assert f"skipped bytes {start}..{start + length + index_length} ({length + index_length} bytes)" in out
    assert "(estimated from its size)" in out and "input truncated: the file ends without a footer" in out
    lost = int(out.split("skipped bytes", 1)[1].split("about ", 1)[1].split()[0])
    # Messages here all have about the same size: the estimate is within one message.
    assert abs(lost - len(chunks[7])) <= 1, out


def test_a_chunks_bytes_removed_lose_that_chunk_only(tmp_path):
    path, fixed = tmp_path / "r.mcap", tmp_path / "fixed.mcap"
    chunks, offsets = write_recording(path)
    start, length, _ = offsets[3]
    data = path.read_bytes()
    cut = data[:start + 1000] + data[start + 5000:]  # 4000 bytes of chunk 3 gone (a lost block)
    path.write_bytes(cut)
    result = recover(path, fixed)
    assert read_indexed(fixed) == flat(chunks[:3] + chunks[4:])
    assert len(result.damaged) == 1 and not result.damaged[0].counted
    assert result.damaged[0].start == start and result.damaged[0].end == offsets[4][0] - 4000
    assert result.damaged[0].lost_messages == len(chunks[3])
    assert not result.truncated and result.unplaced_messages == 0


def test_the_chunk_holding_the_channels_lost_the_summary_places_the_rest_a_killed_file_counts_them(tmp_path):
    path, fixed = tmp_path / "r.mcap", tmp_path / "fixed.mcap"
    chunks, offsets = write_recording(path)
    start, length, _ = offsets[0]  # the schemas and channels were registered in chunk 0
    data = bytearray(path.read_bytes())
    data[start + length // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    result = recover(path, fixed)
    assert read_indexed(fixed) == flat(chunks[1:])  # channels from the finished file's summary
    assert result.channels == 2 and result.unplaced_messages == 0
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(bytes(data[:offsets[FLUSHES - 1][0] + offsets[FLUSHES - 1][1]]))
    result = recover(killed, tmp_path / "fixed2.mcap")
    # No summary: nothing says which topic the later messages were on; counted, not guessed.
    assert result.messages == 0 and result.unplaced_messages == len(flat(chunks[1:]))
    assert result.damaged[0].lost_messages == len(chunks[0])


def test_damage_to_the_end_is_a_truncated_tail_and_an_intact_file_is_copied_whole(tmp_path):
    path, fixed = tmp_path / "r.mcap", tmp_path / "fixed.mcap"
    chunks, offsets = write_recording(path)
    assert recover(path, fixed) == recover(path, tmp_path / "again.mcap")
    result = recover(path, fixed)
    assert read_indexed(fixed) == flat(chunks) and result.damaged == () and not result.truncated
    start, length, _ = offsets[FLUSHES - 1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:start + length // 2])  # killed while writing the last chunk
    result = recover(cut, fixed)
    assert read_indexed(fixed) == flat(chunks[:-1])
    assert result.truncated and result.stop_reason.startswith("the file ends inside a record")
    assert result.damaged[-1].end == start + length // 2


def test_a_real_recording_damaged_in_two_places_keeps_every_other_chunk(tmp_path):
    """A file written by `gearmon record` from a running simulator: one chunk's bytes flipped, a
    block cut out of another; `gearmon recover` keeps the rest, and the holes are exactly those chunks."""
    import zenoh
    from test_reliability_harness import Node, Traffic, client_config, free_port, run_gearmon, wait_for

    port = free_port()
    out = tmp_path / "run.mcap"
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    with Node(["router", "--listen", f"tcp/127.0.0.1:{port}"], tmp_path) as router:
        assert wait_for(lambda: "listening" in router.stderr(), 10), router.stderr()
        with Node(["record", "--out", str(out), "--keys", "gearmon/g1/accel", "--chunk-size", "16384",
                   "--state-timeout", "0.5", *connect], tmp_path) as recorder:
            with zenoh.open(client_config(port)) as session:  # its token: it is subscribed
                assert wait_for(lambda: any(True for _ in session.liveliness().get("gearmon/node/record/*", timeout=1.0)),
                                30), recorder.stderr()
                traffic = Traffic(session)
                sim = run_gearmon(["sim", "--gearbox", "g1", "--speed", "max", "--duration", "3", *connect], tmp_path)
                assert sim.returncode == 0, sim.stderr
                # Until the recorder's status says it has the last sample.
                assert wait_for(lambda: (s := traffic.last("record", "g1")) is not None
                                and s.last_index == round(3 * 30800) - 1, 60), traffic.last("record", "g1")
    with open(out, "rb") as f:
        chunk_indexes = make_reader(f).get_summary().chunk_indexes
    assert len(chunk_indexes) > 20
    original = accel_indices(out)
    assert original == [(k * CHUNK, CHUNK) for k in range(len(original))]  # 3 s, no hole
    data = out.read_bytes()
    flipped, cut = chunk_indexes[5], chunk_indexes[len(chunk_indexes) - 5]
    damaged = bytearray(data)
    damaged[flipped.chunk_start_offset + flipped.chunk_length // 2] ^= 0x01
    mid = cut.chunk_start_offset + cut.chunk_length // 3
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(damaged[:mid]) + bytes(damaged[mid + 4096:]))
    fixed = tmp_path / "fixed.mcap"
    result = run_gearmon(["recover", str(broken), str(fixed)], tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.count("skipped bytes") == 2, result.stdout
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        messages = [m for _, _, m in reader.iter_messages(log_time_order=False)]
        assert reader.get_summary().statistics.message_count == len(messages)
        names = [m.name for m in reader.iter_metadata()]
    assert "gearmon.recording" in names
    got = [(c.first_index, c.samples.size) for c in map(accel_chunk.decode, (accel_protobuf.to_wire(m.data) for m in messages))]

    def in_chunk(ci) -> int:
        with open(out, "rb") as f:  # messages of that chunk in the original file (its log time range)
            return sum(1 for _, _, m in make_reader(f).iter_messages(log_time_order=False)
                       if ci.message_start_time <= m.log_time <= ci.message_end_time)

    expected_lost = in_chunk(flipped) + in_chunk(cut)
    assert len(got) == len(original) - expected_lost
    assert set(got) <= set(original) and got == sorted(got)
    lost = [int(line.split("): ", 1)[1].split()[0 if "about" not in line else 1])
            for line in result.stdout.splitlines() if line.startswith("skipped bytes")]
    assert lost[0] == in_chunk(flipped), result.stdout  # counted from its message index
    assert abs(lost[1] - in_chunk(cut)) <= 1, result.stdout  # estimated (a block of it is gone)


def accel_indices(path) -> list[tuple[int, int]]:
    with open(path, "rb") as f:
        return [(c.first_index, c.samples.size) for c in (
            accel_chunk.decode(accel_protobuf.to_wire(m.data)) for _, _, m in make_reader(f).iter_messages(log_time_order=False))]


def test_a_damaged_summary_loses_nothing(tmp_path):
    path, fixed = tmp_path / "r.mcap", tmp_path / "fixed.mcap"
    chunks, offsets = write_recording(path)
    start, length, index_length = offsets[FLUSHES - 1]
    data = bytearray(path.read_bytes())
    summary_start = start + length + index_length + 13  # after the last chunk's indexes and the DataEnd record
    data[summary_start:summary_start + 8] = b"\xff" * 8
    path.write_bytes(bytes(data))
    result = recover(path, fixed)
    assert read_indexed(fixed) == flat(chunks)
    assert result.damaged == () and not result.truncated and result.stop_reason.startswith("the summary is damaged")


def test_a_fixed_file_that_cannot_be_written_is_one_line_and_none_is_left(tmp_path, capsys):
    from services.cli import main

    path = tmp_path / "r.mcap"
    write_recording(path)
    assert main(["recover", str(path), "/dev/full"]) == 1
    err = capsys.readouterr().err
    assert err == "gearmon recover: error: cannot write /dev/full: No space left on device\n"
    assert main(["recover", str(tmp_path / "missing.mcap"), str(tmp_path / "fixed.mcap")]) == 2  # bad input
    assert "cannot read" in capsys.readouterr().err and not (tmp_path / "fixed.mcap").exists()


def test_a_disk_that_fills_while_writing_fixed_leaves_no_half_file(tmp_path):
    import subprocess

    from test_reliability_harness import GEARMON, on_tmpfs, tmpfs_available

    disk = tmp_path / "disk"
    if not tmpfs_available(disk):
        pytest.skip("needs root and util-linux unshare to mount a small tmpfs")
    path = tmp_path / "r.mcap"
    write_recording(path)  # 320 kB: more than the 64 kB disk holds
    fixed = disk / "fixed.mcap"
    script = '"$@"; echo "exit $?"; ls -A "$0"'
    result = subprocess.run([*on_tmpfs(disk, "size=64k"), "sh", "-c", script, str(disk), *GEARMON, "recover",
                             str(path), str(fixed)], capture_output=True, text=True, timeout=60)
    assert result.stderr == f"gearmon recover: error: cannot write {fixed}: No space left on device\n", result.stderr
    assert result.stdout == "exit 1\n"  # and the disk is empty: no half-written FIXED
