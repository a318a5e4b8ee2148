"""A monitor state file written by an older gearmon still loads, and the stream restored from it
publishes what the older code published after it, to the bit, counting on from the same counters
(tests/data/README.md says how the files were made)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from schemas import accel_chunk
from schemas.messages import MonitorState
from services.monitoring.stream import GearboxStream

DATA = Path(__file__).parent / "data"
FS, CHUNK, WINDOW = 30800.0, 308, 2800


def _signal() -> np.ndarray:
    """The stream the files were made from (the same generator and seed)."""
    x = np.random.default_rng(15).normal(0.0, 0.078, 40 * WINDOW).astype(np.float32)
    x[30 * WINDOW:] *= 1.5
    return x


def _published(messages) -> list:
    out = []
    for topic, chart, message in messages:
        if topic == "baseline":
            continue
        message = message() if callable(message) else message
        out.append([topic, chart, json.loads(message.model_dump_json())])
    return out


def test_a_state_saved_by_b8448ca_restores_and_goes_on_as_that_code_did():
    saved = MonitorState.model_validate_json((DATA / "monitor-state-b8448ca.json").read_text())
    expected = json.loads((DATA / "monitor-state-b8448ca.continued.json").read_text())
    stream = GearboxStream.restored(saved, "monitor-old")
    assert stream.counters == saved.counters  # the status goes on from the saved counts
    x = _signal()
    published = []
    for i in range(20 * WINDOW + 1000, 40 * WINDOW, CHUNK):  # overlaps the saved end: one stale chunk
        stream.accept_accel(accel_chunk.encode(i, FS, i / FS, x[i:i + CHUNK]))
        published += _published(stream.flush())
    assert [m[0] for m in published].count("alarm") >= 1
    assert published == expected["continuation"]
    status = json.loads(stream.status().model_dump_json())
    assert status["counters"] == expected["status_counters"]


def test_a_state_saved_now_restores_to_the_same_state():
    saved = MonitorState.model_validate_json((DATA / "monitor-state-b8448ca.json").read_text())
    stream = GearboxStream.restored(saved, "monitor-new")
    again = GearboxStream.restored(stream.state(), "monitor-new")
    assert again.state().model_dump_json() == stream.state().model_dump_json()
    assert again.counters == stream.counters
