"""Schemas: the checked-in JSON Schema matches the models; the binary chunk round-trips and is
decodable from its document with numpy alone; malformed payloads are rejected with a clear error."""

import json
import re
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from schemas import accel_chunk, keys
from schemas.generate import JSON_DIR, render, schemas
from schemas.messages import MESSAGES, SCHEMA_VERSION, Alarm

REQUIRED_FILES = ["accel_chunk", "tach", "feature_sample", "chart_point", "alarm", "node_status", "monitor_state"]


def test_checked_in_json_schema_matches_models():
    for name, schema in schemas().items():
        path = JSON_DIR / f"{name}.schema.json"
        assert path.exists(), f"{path} missing: run python -m schemas.generate"
        assert path.read_text() == render(schema), f"{path.name} drifted: run python -m schemas.generate"
    assert set(REQUIRED_FILES) <= set(schemas())


def test_the_generated_reference_is_current_and_covers_every_format():
    from schemas.generate import REFERENCE
    from schemas.reference import render_reference

    text = REFERENCE.read_text()
    assert text == render_reference(schemas()), "docs/formats.md drifted: run python -m schemas.generate"
    for key in (keys.accel("<gearbox>"), keys.chart("<gearbox>", "<chart>"), keys.state("<gearbox>"), keys.source("<gearbox>")):
        assert f"`{key}`" in text
    for name in schemas():
        assert f"### {name}\n" in text
    assert "repeated float samples = 6;" in text and "| 48 | `<f4` × n_samples | samples |" in text


def test_every_schema_is_valid_and_requires_schema_version():
    for name in REQUIRED_FILES:
        schema = json.loads((JSON_DIR / f"{name}.schema.json").read_text())
        jsonschema.Draft202012Validator.check_schema(schema)
        assert "schema_version" in schema["required"]


def test_alarm_has_the_documented_fields():
    schema = json.loads((JSON_DIR / "alarm.schema.json").read_text())
    required = set(schema["required"])
    assert {
        "schema_version", "gearbox", "chart", "feature", "window_index", "window_start_s", "window_end_s",
        "statistic", "cl", "ucl", "direction", "transition", "severity",
    } <= required
    # lcl may be None (an upper one-sided chart): then it is absent, never null
    assert "lcl" not in required and schema["properties"]["lcl"]["type"] == "number"


def test_alarm_json_validates_against_schema_file_and_round_trips():
    alarm = Alarm(
        gearbox="gb1", chart="ewma", feature="std", window_index=12, window_start_s=1.0909, window_end_s=1.1818,
        statistic=0.0812, cl=0.07839, ucl=0.0806, lcl=0.0762, direction="above", transition="raised", severity="alarm",
    )
    doc = json.loads(alarm.model_dump_json())
    jsonschema.validate(doc, json.loads((JSON_DIR / "alarm.schema.json").read_text()))
    assert Alarm.model_validate_json(alarm.model_dump_json()) == alarm
    bad = dict(doc, direction="sideways")
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, json.loads((JSON_DIR / "alarm.schema.json").read_text()))


def test_an_alarm_reads_as_one_line():
    raised = Alarm(
        gearbox="gb1", chart="ewma", feature="std", window_index=110, window_start_s=10.0, window_end_s=10.0909,
        statistic=0.0796194, cl=0.0784053, ucl=0.0788821, lcl=0.0779291, direction="above", transition="raised",
        severity="alarm",
    )
    assert raised.line() == ("RAISED   gb1 ewma(std) window 110 [10.000, 10.091) s: 0.079619 above "
                             "(limits 0.077929 .. 0.078882, cl 0.078405)")
    upper_only = raised.model_copy(update={"lcl": None, "transition": "cleared", "chart": "cusum", "severity": "warning"})
    assert upper_only.line().startswith("CLEARED  gb1 cusum(std) window 110") and "(limits - .. 0.078882" in upper_only.line()


def test_unknown_schema_version_is_rejected():
    with pytest.raises(ValueError, match="schema_version"):
        MESSAGES["alarm"].model_validate({"schema_version": SCHEMA_VERSION + 1})


def _decode_from_document(payload: bytes):
    """A decoder written from schemas/accel_chunk.md alone (its code block, executed as printed)."""
    text = (Path(accel_chunk.__file__).with_name("accel_chunk.md")).read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S).group(1)
    namespace: dict = {}
    exec(code, namespace)  # noqa: S102 - the documented decoder is the thing under test
    return namespace["decode"](payload)


@given(
    first=st.integers(0, 2**53),
    n=st.integers(0, 700),
    rate=st.floats(1.0, 1e6),
    units=st.sampled_from(["m/s^2", "g", "V", "abcdefghijkl"]),
    seed=st.integers(0, 2**32 - 1),
)
def test_chunk_round_trip_and_third_party_decode(first, n, rate, units, seed):
    samples = np.random.default_rng(seed).normal(0.0, 0.1, n)
    payload = accel_chunk.encode(first, rate, first / rate, samples, units=units)
    assert len(payload) == 48 + 4 * n
    chunk = accel_chunk.decode(payload)
    assert (chunk.first_index, chunk.sample_rate, chunk.sensor_time_s, chunk.units) == (first, rate, first / rate, units)
    np.testing.assert_array_equal(chunk.samples, samples.astype(np.float32))
    header, third_party = _decode_from_document(payload)
    assert int(header["first_index"]) == first and float(header["sample_rate"]) == rate
    np.testing.assert_array_equal(third_party, chunk.samples)


def test_decoded_chunk_validates_against_its_json_schema():
    chunk = accel_chunk.decode(accel_chunk.encode(308, 30800.0, 0.01, np.linspace(-1, 1, 308)))
    doc = json.loads(chunk.to_message().model_dump_json())
    jsonschema.validate(doc, json.loads((JSON_DIR / "accel_chunk.schema.json").read_text()))  # raises if not
    assert doc["first_index"] == 308 and doc["sample_rate"] == 30800.0 and len(doc["samples"]) == 308


@pytest.mark.parametrize(
    "mangle, message",
    [
        (lambda p: p[:20], "shorter than"),
        (lambda p: b"XXXX" + p[4:], "bad magic"),
        (lambda p: p[:4] + (9).to_bytes(2, "little") + p[6:], "schema_version"),
        (lambda p: p + b"\0\0", "does not match"),
        (lambda p: p[:-4], "does not match"),
    ],
)
def test_malformed_chunk_is_rejected_clearly(mangle, message):
    payload = accel_chunk.encode(0, 30800.0, 0.0, np.zeros(10))
    with pytest.raises(accel_chunk.ChunkDecodeError, match=message):
        accel_chunk.decode(mangle(payload))


def test_encode_rejects_bad_arguments():
    with pytest.raises(ValueError, match="first_index"):
        accel_chunk.encode(-1, 30800.0, 0.0, np.zeros(3))
    with pytest.raises(ValueError, match="units"):
        accel_chunk.encode(0, 30800.0, 0.0, np.zeros(3), units="metres per second squared")
    with pytest.raises(ValueError, match="one-dimensional"):
        accel_chunk.encode(0, 30800.0, 0.0, np.zeros((2, 3)))


def test_keys_are_defined_once_and_patterns_normalise():
    assert keys.accel("gb1") == "gearmon/gb1/accel"
    assert keys.chart("gb1", "ewma") == "gearmon/gb1/chart/ewma"
    assert keys.state("gb1") == "gearmon/gb1/state"
    assert keys.gearbox_of("gearmon/gb7/alarm") == "gb7" and keys.topic_of("gearmon/gb7/chart/x") == "chart"
    assert keys.check_gearbox_pattern("gb-*") == "gb-$*"
    assert keys.check_gearbox_pattern("gb-$*") == "gb-$*"
    assert keys.check_gearbox_pattern("*") == "*"
    with pytest.raises(ValueError, match="gearbox pattern"):
        keys.check_gearbox_pattern("a/b")
    with pytest.raises(ValueError, match="gearbox id"):
        keys.check_gearbox_id("gb 1")
    with pytest.raises(ValueError, match="gearbox id"):
        keys.check_gearbox_id("node")


def test_struct_and_documented_dtype_describe_the_same_header():
    assert accel_chunk.HEADER_STRUCT.size == accel_chunk.HEADER_DTYPE.itemsize == 48
    values = (b"GMAC", 1, 48, 123456789, 30800.0, 4008.3, 308, b"m/s^2")
    header = np.frombuffer(accel_chunk.HEADER_STRUCT.pack(*values), accel_chunk.HEADER_DTYPE)[0]
    assert tuple(header.item()) == values
