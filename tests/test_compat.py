"""Recordings made by the previous release (gearmon 0.1.0: tests/data/README.md) read by every
reader of this one, and the same recording rewritten by this release read the same way: inspect,
analyze, recover, the viewer and replay (onto real Zenoh) see the same messages in their wire
form, whichever release wrote the file. What a reader may rely on across versions is in
docs/ecosystem.md (version policy)."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import accel_chunk, keys
from schemas.messages import Alarm, ChartPoint, FeatureSample, NodeStatus, Tach
from services.tools.analysis import analyze
from schemas.recording import ACCEL_ENCODING, ACCEL_PROTOBUF
from services.recording.inspect import summarize
from services.recording.reader import RecordingReader
from services.recording.recover import recover
from services.recording.writer import Received, RecordingWriter
from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from services.nodes.up import free_port
from tests.test_record import _wait_matching

OLD = Path(__file__).resolve().parent / "data" / "recording-0.1.0.mcap"
MODELS = {"tach": Tach, "feature": FeatureSample, "chart": ChartPoint, "alarm": Alarm, "status": NodeStatus}


def wire_messages(path: Path) -> list[tuple[str, int, bytes]]:
    return [(m.topic, m.log_time, m.data) for m in RecordingReader(path).messages()]


@pytest.fixture(scope="module")
def rewritten(tmp_path_factory) -> Path:
    """The old recording's messages as this release's recorder writes them (write_received, as
    received), with the old metadata."""
    path = tmp_path_factory.mktemp("compat") / "new.mcap"
    reader = RecordingReader(OLD)
    items = [Received(m.topic, m.data, "", m.log_time) for m in reader.messages()]
    writer = RecordingWriter(path)
    for name, data in reader.metadata_records:
        writer.add_metadata(name, data)
    done = 0
    while done < len(items):
        done += writer.write_received(items, done)
    writer.close()
    return path


def test_the_fixture_is_what_the_previous_release_wrote():
    with open(OLD, "rb") as f:
        reader = make_reader(f)
        encodings = {c.topic: c.message_encoding for c in reader.get_summary().channels.values()}
        names = [m.name for m in reader.iter_metadata()]
    assert encodings[keys.accel("gb1")] == ACCEL_ENCODING
    assert len(names) > len(set(names))  # 0.1.0 repeated metadata names
    assert any(b'"direction":null' in d for t, _, d in wire_messages(OLD) if "/chart/" in t)  # and wrote nulls


@pytest.mark.parametrize("which", ["old", "new"])
def test_inspect_reads_both(which, rewritten):
    path = OLD if which == "old" else rewritten
    s = summarize(path)
    assert s.complete and not s.truncated and s.messages == 612
    accel = {c.topic: c for c in s.channels}[keys.accel("gb1")]
    assert (accel.messages, accel.samples, accel.gaps, accel.undecodable) == (260, 80080, 0, 0)
    assert set(s.sources) == {"gb1"}
    schema = {sc["name"] for sc in s.schemas}
    assert ("gearmon.accel_chunk" if which == "old" else "gearmon.AccelChunk") in schema


def test_the_new_file_holds_the_same_messages_and_every_json_one_parses_with_this_release(rewritten):
    old, new = wire_messages(OLD), wire_messages(rewritten)
    assert old == new
    with open(rewritten, "rb") as f:
        encodings = {c.topic: c.message_encoding for c in make_reader(f).get_summary().channels.values()}
    assert encodings[keys.accel("gb1")] == ACCEL_PROTOBUF[0]
    for topic, _, data in old:
        kind = keys.topic_of(topic)
        if kind == "accel":
            accel_chunk.decode(data)
        else:
            MODELS[kind].model_validate_json(data)  # 0.1.0 wrote null where this release leaves fields out


@pytest.mark.parametrize("which", ["old", "new"])
def test_analyze_finds_the_alarms_the_live_monitor_raised(which, rewritten):
    path = OLD if which == "old" else rewritten
    recorded = [json.loads(d) for t, _, d in wire_messages(OLD) if keys.topic_of(t) == "alarm"]
    found: list[Alarm] = []
    analysis = analyze(path, from_recording=True, on_alarm=found.append)
    assert not analysis.truncated and recorded
    assert [(a.chart, a.window_index, a.transition) for a in found] == \
        [(a["chart"], a["window_index"], a["transition"]) for a in recorded]


@pytest.mark.parametrize("which", ["old", "new"])
def test_recover_copies_either_and_names_each_metadata_record_once(which, rewritten, tmp_path):
    path = OLD if which == "old" else rewritten
    fixed = tmp_path / "fixed.mcap"
    result = recover(path, fixed)
    assert result.messages == 612 and not result.damaged
    assert wire_messages(fixed) == wire_messages(path)
    with open(fixed, "rb") as f:
        names = [m.name for m in make_reader(f).iter_metadata()]
    assert len(names) == len(set(names))
    reader = RecordingReader(fixed)
    list(reader.messages())
    assert "gearmon.monitor_state/gb1" in reader.metadata and "gearmon.source/gb1" in reader.metadata


@pytest.mark.parametrize("which", ["old", "new"])
def test_the_viewer_shows_either(which, rewritten, tmp_path):
    from rrd import recorded_rows
    from services.settings import ViewConfig
    from services.viewer.offline import view_recording

    path = OLD if which == "old" else rewritten
    out = tmp_path / "v.rrd"
    result = view_recording(path, ViewConfig(sink="none", save=out))
    assert result.gearboxes == ["gb1"] and not any(result.rejected.values()), result.rejected
    rows = recorded_rows(out)
    assert any("accel" in entity for entity in rows), sorted(rows)


@pytest.mark.parametrize("which", ["old", "new"])
def test_replay_publishes_the_payloads_as_they_travelled(which, rewritten):
    from services.nodes.replay import ReplayConfig, main as replay

    path = OLD if which == "old" else rewritten
    expected = [d for t, _, d in wire_messages(OLD) if t == keys.accel("gb1")]
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    got: list[tuple[bytes, str]] = []
    done = threading.Event()

    def on_sample(sample):
        got.append((sample.payload.to_bytes(), str(sample.encoding)))
        if len(got) == len(expected):
            done.set()

    with open_session(zenoh_config(mode="router", listen=[endpoint])), \
            open_session(zenoh_config(connect=[endpoint])) as listener, \
            open_session(zenoh_config(connect=[endpoint])) as player:
        subscriber = listener.declare_subscriber(keys.accel("gb1"), on_sample)
        probe = player.declare_publisher(keys.accel("gb1"))
        _wait_matching(probe)  # the player's session knows the subscriber before the replay starts
        probe.undeclare()
        replay(ReplayConfig(file=path, speed="max", keys=[keys.accel("gb1")]), session=player)
        assert done.wait(30), f"{len(got)} of {len(expected)}"
        subscriber.undeclare()
    assert [p for p, _ in got] == expected
    assert {e for _, e in got} == {"application/octet-stream"}
