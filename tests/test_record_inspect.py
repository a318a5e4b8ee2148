"""inspect: channels, counts, spans, sample gaps and overlaps, schemas, metadata; truncated and
foreign files."""

from __future__ import annotations

import json

import numpy as np

from schemas import accel_chunk, keys
from schemas.recording import RECORDING_METADATA, channel_spec_for
from services.recording.inspect import render, summarize
from services.recording.writer import RecordingWriter
from tests.test_record import alarm_payload

FS = 30800.0


def write(path, firsts, extra=()):
    writer = RecordingWriter(path)
    writer.add_metadata(RECORDING_METADATA, {"gearmon_version": "test"})
    for i, first in enumerate(firsts):
        payload = accel_chunk.encode(first, FS, first / FS, np.zeros(100))
        writer.write(channel_spec_for(keys.accel("gb1")), payload, log_time=10**18 + i * 10**7, publish_time=0)
    for key, payload in extra:
        writer.write(channel_spec_for(key), payload, log_time=10**18, publish_time=0)
    writer.close()


def test_counts_gaps_overlaps_and_schemas(tmp_path):
    path = tmp_path / "r.mcap"
    # 0..300 contiguous, then 50 samples missing, then a repeated chunk
    write(path, [0, 100, 200, 350, 450, 450], extra=[(keys.alarm("gb1"), alarm_payload(1)), (keys.accel("gb2"), b"junk")])
    s = summarize(path)
    assert s.complete and not s.truncated and s.messages == 8
    accel = {c.topic: c for c in s.channels}[keys.accel("gb1")]
    assert (accel.messages, accel.samples, accel.first_sample, accel.end_sample) == (6, 600, 0, 550)
    assert (accel.gaps, accel.missing_samples, accel.overlaps, accel.gap_list) == (1, 50, 1, [(300, 350)])
    assert {c.topic: c for c in s.channels}[keys.accel("gb2")].undecodable == 1
    assert [sc["name"] for sc in s.schemas] == ["gearmon.AccelChunk", "gearmon.alarm"]
    assert (s.last_log_ns - s.first_log_ns) == 5 * 10**7
    text = render(s)
    assert "gap: expected sample 300, got 350 (50 missing)" in text
    assert "gearmon.recording: gearmon_version=test" in text


def test_truncated_file_says_so(tmp_path, capsys):
    from services.cli import main

    path = tmp_path / "r.mcap"
    write(path, [0, 100])
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:-40])
    # Summarised as far as readable; exit 2 and one stderr line: the file is damaged.
    assert main(["inspect", str(cut), "--json"]) == 2
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert doc["truncated"] and doc["messages"] == 2
    assert captured.err.count("\n") == 1 and "cut.mcap is truncated" in captured.err
    assert main(["inspect", str(tmp_path / "nope.mcap")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
