"""A real recording as the tools people already use read it: every channel decodable and plottable
by Foxglove / Lichtblick (their JSON Schema parser, rule for rule, and the protobuf library on the
acceleration), every message valid against its schema, and `rerun mcap check` clean (one timebase
a topic, unique metadata names).

The recording is made live: a router in this process, then a monitor (three charts), a recorder
and a simulator whose crack raises alarms, as subprocesses, stopped with SIGINT."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from mcap.reader import make_reader

from schemas import accel_chunk, accel_protobuf, keys
from services.recording.reader import RecordingReader
from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from services.nodes.up import NodeProcess, free_port
from tests.foxglove_json_schema import SchemaRejected, parse_json_schema, plottable_paths
from tests.test_analyze import wait_alive

GEARBOX = "gbx"
LEARN, DURATION, ONSET = 10, 3.0, 1.2
WINDOWS = round(DURATION * 30800) // 2800


def windows_charted(session) -> int:
    for reply in session.get(keys.state(GEARBOX), timeout=1.0):
        if reply.ok is not None:
            return json.loads(reply.ok.payload.to_bytes())["counters"].get("windows", -1)
    return -1


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("eco")
    net = f"tcp/127.0.0.1:{free_port()}"
    nodes = []
    try:
        with open_session(zenoh_config(mode="router", listen=[net])), open_session(zenoh_config(connect=[net])) as s:
            monitor = NodeProcess("monitor", "--connect", net, "--gearbox", GEARBOX, "--learn", str(LEARN),
                                  "--charts", "shewhart", "ewma", "cusum", "--state-dir", str(tmp / "state"))
            recorder = NodeProcess("record", "--connect", net, "--out", str(tmp / "run.mcap"))
            nodes += [monitor, recorder]
            wait_alive(s, "monitor")
            wait_alive(s, "record")
            sim = NodeProcess("sim", "--gearbox", GEARBOX, "--connect", net, "--crack", "0.1",
                              "--onset", f"{ONSET:g}", "--duration", f"{DURATION:g}", "--speed", "4")
            nodes.append(sim)
            assert sim.wait(90) == 0
            deadline = time.monotonic() + 60
            while windows_charted(s) < WINDOWS:
                assert time.monotonic() < deadline, "the monitor did not chart every window"
                time.sleep(0.1)
            assert recorder.stop(30) == 0
            assert monitor.stop(30) == 0
    finally:
        for node in reversed(nodes):
            if node.alive():
                node.stop(15)
    return tmp / "run.mcap"


def channels(path: Path) -> dict[str, tuple]:
    """topic -> (channel, schema, [message data]) read with the mcap package's own reader."""
    out: dict[str, tuple] = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, (channel, schema, []))[2].append(message.data)
    return out


# (message encoding, schema encoding) pairs Foxglove's and Lichtblick's parseChannel decode.
WELL_KNOWN = {("json", "jsonschema"), ("protobuf", "protobuf"), ("flatbuffer", "flatbuffer"),
              ("ros1", "ros1msg"), ("cdr", "ros2msg")}


def test_every_channel_has_a_well_known_encoding_and_a_schema_the_viewers_parse(recording):
    found = channels(recording)
    kinds = {keys.topic_of(t) for t in found}
    assert kinds == {"accel", "tach", "feature", "chart", "alarm", "status"}, kinds
    assert {t for t in found if keys.topic_of(t) == "chart"} == {keys.chart(GEARBOX, c) for c in ("shewhart", "ewma", "cusum")}
    for topic, (channel, schema, messages) in found.items():
        assert (channel.message_encoding, schema.encoding) in WELL_KNOWN, topic
        if schema.encoding == "jsonschema":
            document = json.loads(schema.data)
            # Both the current parser and the releases before it (no "properties": an error).
            parse_json_schema(document, schema.name)
            parse_json_schema(document, schema.name, strict_properties=True)
            validator = jsonschema.Draft202012Validator(document)
            for data in messages:
                validator.validate(json.loads(data))


def test_the_fields_an_engineer_plots_are_plottable_fields(recording):
    found = channels(recording)
    paths = {}
    for topic, (_, schema, _) in found.items():
        if schema.encoding == "jsonschema":
            paths[keys.topic_of(topic) if keys.topic_of(topic) != "chart" else topic.rsplit("/", 1)[1]] = \
                plottable_paths(parse_json_schema(json.loads(schema.data), schema.name), schema.name)
    for name in ("std", "rms", "kurtosis", "crest_factor", "fm4", "na4"):
        assert paths["feature"][f".values.{name}"] == "float64"
    for chart in ("shewhart", "ewma", "cusum"):
        for field in (".x", ".statistic", ".cl", ".ucl", ".lcl", ".out_of_control"):
            assert field in paths[chart], (chart, field)
    assert ".extra.c_plus" in paths["cusum"] and ".extra.c_minus" in paths["cusum"]
    for field in (".statistic", ".ucl", ".lcl", ".window_index"):
        assert field in paths["alarm"]
    for field in (".last_index", ".sensor_fault", ".counters.samples", ".counters.windows", ".counters.alarms"):
        assert field in paths["status"], field
    assert ".pulse_indices[:]" in paths["tach"]
    # the values the plots show are in the messages under those names
    feature = json.loads(found[keys.feature(GEARBOX)][2][-1])
    assert feature["values"]["std"] > 0
    cusum = json.loads(found[keys.chart(GEARBOX, "cusum")][2][-1])
    assert set(cusum["extra"]) >= {"c_plus", "c_minus"}


def test_a_null_field_is_absent_so_every_field_has_one_type(recording):
    found = channels(recording)
    for topic, (_, schema, messages) in found.items():
        if schema.encoding == "jsonschema":
            assert "anyOf" not in schema.data.decode(), topic
            assert all(b":null" not in data for data in messages), topic
    # an upper one-sided chart (CUSUM's lcl is -H, EWMA's and Shewhart's both sides): direction
    # is absent while in control, there when out
    points = [json.loads(d) for d in found[keys.chart(GEARBOX, "ewma")][2]]
    assert any("direction" not in p and not p["out_of_control"] for p in points)
    assert all(("direction" in p) == p["out_of_control"] for p in points)


def test_the_acceleration_is_protobuf_that_the_protobuf_library_decodes_to_the_samples_sent(recording):
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    channel, schema, messages = channels(recording)[keys.accel(GEARBOX)]
    assert (channel.message_encoding, schema.encoding, schema.name) == ("protobuf", "protobuf", "gearmon.AccelChunk")
    pool = descriptor_pool.DescriptorPool()
    for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(file)
    descriptor = pool.FindMessageTypeByName(schema.name)  # as Foxglove looks it up: by the schema name
    assert descriptor.fields_by_name["samples"].is_packed
    AccelChunk = message_factory.GetMessageClass(descriptor)
    # what the gearmon reader gives (the wire form) is what the protobuf library decodes
    wire = [m.data for m in RecordingReader(recording).messages() if m.topic == keys.accel(GEARBOX)]
    assert len(wire) == len(messages) == round(DURATION * 30800) // 308
    expected_first = 0
    for data, payload in zip(messages, wire):
        message = AccelChunk.FromString(data)
        chunk = accel_chunk.decode(payload)
        assert message.first_index == chunk.first_index == expected_first
        assert message.sample_rate == chunk.sample_rate == 30800.0
        assert message.sensor_time_s == chunk.sensor_time_s and message.units == chunk.units == "m/s^2"
        assert np.array_equal(np.array(message.samples, dtype=np.float32), chunk.samples)
        expected_first += chunk.samples.size


def rerun_cli() -> str | None:
    return shutil.which("rerun") or (str(Path(sys.executable).with_name("rerun")) if Path(sys.executable).with_name("rerun").exists() else None)


def test_rerun_mcap_check_is_clean(recording):
    cli = rerun_cli()
    if cli is None:
        pytest.skip("the rerun CLI of rerun-sdk is not installed next to this Python")
    result = subprocess.run([cli, "mcap", "check", "--full", str(recording)], capture_output=True, text=True,
                            timeout=300, env={**os.environ, "RUST_LOG": "warn"})
    assert result.returncode == 0, result.stdout + result.stderr
    rows = [line for line in result.stdout.splitlines() if "/gearmon/" in line]
    assert rows and all(line.split()[0] == "ok" for line in rows), result.stdout
    assert "WARN" not in result.stderr and "appears in multiple" not in result.stderr, result.stderr


def test_one_timebase_a_topic_and_unique_metadata_names(recording):
    publish = defaultdict(list)
    with open(recording, "rb") as f:
        reader = make_reader(f)
        for _, channel, message in reader.iter_messages(log_time_order=True):
            publish[channel.topic].append(message.publish_time)
        names = [m.name for m in reader.iter_metadata()]
    # the status of the simulator and of the monitor share a key: publish time = receive time there
    assert all(b >= a for a, b in zip(publish[keys.status(GEARBOX)], publish[keys.status(GEARBOX)][1:]))
    assert len(names) == len(set(names)), names
    assert sum(n.startswith(f"gearmon.monitor_state/{GEARBOX}") for n in names) >= 2
    reader = RecordingReader(recording)
    list(reader.messages())
    assert f"gearmon.monitor_state/{GEARBOX}" in reader.metadata  # readers see the base name


def test_the_parser_port_keeps_the_upstream_cases():
    """parseJsonSchema.test.ts of lichtblick-suite, case by case."""
    for bad, message in [
        ({}, 'Expected "type": "object"'),
        ({"type": 3}, 'Expected "type": "object"'),
        ({"type": "string"}, 'Expected "type": "object"'),
        ({"type": "object", "properties": {"x": {"type": "null"}}}, 'Unsupported type "null" for x'),
        ({"type": "object", "properties": {"x": {"type": "string", "contentEncoding": "X"}}}, 'Unsupported contentEncoding "X"'),
        ({"type": "object", "properties": {"x": {"type": "array", "items": {"type": "string", "contentEncoding": "base64"}}}},
         'Unsupported contentEncoding "base64" for array item'),
        # what pydantic writes for a field that may be None: the error the issue reported
        ({"type": "object", "properties": {"direction": {"anyOf": [{"type": "string"}, {"type": "null"}]}}},
         "Unsupported type undefined for direction"),
    ]:
        with pytest.raises(SchemaRejected, match=message):
            parse_json_schema(bad, "X")
    assert parse_json_schema({"type": "object", "properties": {}}, "Foo") == {"Foo": []}
    scalars = {"str": {"type": "string"}, "bin": {"type": "string", "contentEncoding": "base64"},
               "num": {"type": "number"}, "int": {"type": "integer"}, "uint": {"type": "integer", "minimum": 0},
               "uint2": {"type": "integer", "exclusiveMinimum": 0}, "bool": {"type": "boolean"}}
    assert parse_json_schema({"type": "object", "properties": scalars}, "Foo") == {"Foo": [
        {"name": "str", "type": "string"}, {"name": "bin", "type": "uint8", "isArray": True},
        {"name": "num", "type": "float64"}, {"name": "int", "type": "int32"}, {"name": "uint", "type": "uint32"},
        {"name": "uint2", "type": "uint32"}, {"name": "bool", "type": "bool"}]}
    arrays = {k: {"type": "array", "items": v} for k, v in scalars.items() if k != "bin"}
    assert parse_json_schema({"type": "object", "properties": arrays}, "Foo") == {"Foo": [
        {"name": "str", "type": "string", "isArray": True}, {"name": "num", "type": "float64", "isArray": True},
        {"name": "int", "type": "int32", "isArray": True}, {"name": "uint", "type": "uint32", "isArray": True},
        {"name": "uint2", "type": "uint32", "isArray": True}, {"name": "bool", "type": "bool", "isArray": True}]}
    nested = {"type": "object", "properties": {"bar": {"type": "object", "properties": {"str": {"type": "string"}}}}}
    assert parse_json_schema(nested, "Foo") == {
        "Foo.bar": [{"name": "str", "type": "string"}], "Foo": [{"name": "bar", "type": "Foo.bar", "isComplex": True}]}
    deep = {"type": "object", "properties": {"nested": {"type": "object", "properties": {
        "bar": {"type": "array", "items": {"type": "object", "properties": {"bin3": {"type": "string", "contentEncoding": "base64"}}}}}}}}
    assert parse_json_schema(deep, "Foo")["Foo.nested"] == [
        {"name": "bar", "type": "Foo.nested.bar", "isComplex": True, "isArray": True}]
    assert parse_json_schema(deep, "Foo")["Foo.nested.bar"] == [{"name": "bin3", "type": "uint8", "isArray": True}]
    enum = {"type": "object", "properties": {"level": {"oneOf": [{"title": "X", "const": 1}, {"title": "Y", "const": 2}]}}}
    assert parse_json_schema(enum, "Log") == {"Log": [
        {"name": "X", "type": "uint32", "isConstant": True, "value": 1},
        {"name": "Y", "type": "uint32", "isConstant": True, "value": 2}, {"name": "level", "type": "uint32"}]}
    assert parse_json_schema({"type": "object"}, "Any object") == {"Any object": []}
    with pytest.raises(SchemaRejected):
        parse_json_schema({"type": "object"}, "Any object", strict_properties=True)


def test_the_checked_in_schemas_parse_too():
    """Every message schema in schemas/json/, as other tools take it from the repository."""
    from schemas.messages import MESSAGES

    root = Path(__file__).resolve().parents[1] / "schemas" / "json"
    for name in MESSAGES:
        document = json.loads((root / f"{name}.schema.json").read_text())
        parse_json_schema(document, f"gearmon.{name}", strict_properties=True)
        assert "anyOf" not in json.dumps(document), name


def test_the_protobuf_form_gives_back_every_payload_exactly():
    rng = np.random.default_rng(1)
    payloads = [accel_chunk.encode(i * 308, 30800.0, i * 308 / 30800.0, rng.normal(size=308)) for i in range(5)]
    payloads += [accel_chunk.encode(0, 1.0, float("nan"), np.array([np.inf, -0.0], dtype=np.float32), units=""),
                 accel_chunk.encode(2**40, 51200.0, 1e9, np.zeros(0)), b"junk", b"", payloads[0][:-4],
                 b"GMAC" + payloads[0][4:6] + b"\x40\x00" + payloads[0][8:]]  # another header size
    for payload in payloads:
        stored = accel_protobuf.from_wire(payload)
        assert accel_protobuf.to_wire(stored) == payload
    assert accel_protobuf.fields_of(accel_protobuf.from_wire(b"junk")) == {7: b"junk"}


def test_every_foxglove_path_in_the_docs_names_a_recorded_topic_and_a_parsed_field(recording):
    """docs/ecosystem.md's message paths (gb1 there, GEARBOX here) against the recording."""
    import re

    text = (Path(__file__).resolve().parents[1] / "docs" / "ecosystem.md").read_text()
    found = channels(recording)
    parsed = {}
    for topic, (_, schema, _) in found.items():
        if schema.encoding == "jsonschema":
            parsed[topic] = plottable_paths(parse_json_schema(json.loads(schema.data), schema.name), schema.name)
    parsed[keys.accel(GEARBOX)] = {".samples[:]": "float32", ".first_index": "uint64", ".sample_rate": "float64",
                                   ".sensor_time_s": "float64"}  # the protobuf message's fields
    paths = re.findall(r"`(gearmon/[A-Za-z0-9_/-]+)(\{[^}`]*\})?((?:\.[A-Za-z0-9_]+(?:\[:\])?)+)`", text)
    assert len(paths) >= 12, paths
    for topic, condition, field in paths:
        topic = topic.replace("/gb1/", f"/{GEARBOX}/")
        assert topic in parsed, topic
        if field not in parsed[topic]:  # a string field (alarm.transition) is offered too, not plotted
            schema = json.loads(found[topic][1].data)
            assert field.lstrip(".") in schema["properties"], (topic, field)
        if condition:
            name = re.match(r'\{(\w+)==', condition).group(1)
            assert name in json.loads(found[topic][1].data)["properties"], condition


def test_view_save_writes_few_large_chunks(recording, tmp_path):
    """A file-only view batches for the file: far fewer chunks (each carries its Arrow schema) and a
    smaller .rrd than the same view batched for a live viewer, with every row kept."""
    from rerun.chunk import RrdReader

    from services.settings import ViewConfig
    from services.viewer.offline import view_recording
    from services.viewer.sinks import new_recording

    def stats(path):
        chunks = rows = 0
        for chunk in RrdReader(str(path)).stream():
            chunks += 1
            rows += chunk.num_rows
        return chunks, rows, path.stat().st_size

    compact, live = tmp_path / "compact.rrd", tmp_path / "live.rrd"
    view_recording(recording, ViewConfig(sink="none", save=compact))
    # as a viewer is fed: envelope columns of 0.1 s, the batcher's default flush
    view_recording(recording, ViewConfig(sink="none", save=live, trace_batch=0.1), recording=new_recording())
    (c_chunks, c_rows, c_size), (l_chunks, l_rows, l_size) = stats(compact), stats(live)
    assert c_rows == l_rows
    assert c_chunks * 2 < l_chunks and c_size < l_size, (c_chunks, l_chunks, c_size, l_size)
