"""The monitor node's loop pieces with real Zenoh sessions on 127.0.0.1: routes per key, alarms put at
once while a turn's features and chart points wait for its end, the finiteness check, gc freezing.
"""

from __future__ import annotations

import gc
import json
import time

import numpy as np
import pytest
import zenoh

from schemas import accel_chunk, keys
from services.settings import MonitorNodeConfig
from services.nodes.monitor import MonitorNode
from services.nodes.session import open_session
from services.settings.zenoh import zenoh_config
from services.nodes.up import free_port

FS = 30800.0
WINDOW = 2800
LEARN = 5


@pytest.fixture
def net(tmp_path):
    """A router, the monitor's session and an observer's, all on loopback."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with open_session(zenoh_config(mode="router", listen=[endpoint])), \
            open_session(zenoh_config(connect=[endpoint])) as session, \
            open_session(zenoh_config(connect=[endpoint])) as observer:
        config = MonitorNodeConfig(connect=[endpoint], learn=LEARN, state_dir=tmp_path / "state")
        yield MonitorNode(config, session, "monitor-test"), observer


def chunks(gearbox: str, signal: np.ndarray, first: int = 0, size: int = 308) -> list[tuple[str, bytes]]:
    """The (key, payload) samples the loop takes from its inbox for ``signal`` cut into chunks."""
    return [(keys.accel(gearbox), accel_chunk.encode(first + i, FS, (first + i) / FS, signal[i:i + size]))
            for i in range(0, len(signal), size)]


def wait_for(handler, n: int, timeout: float = 10.0) -> list:
    got, deadline = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        sample = handler.try_recv()
        if sample is None:
            time.sleep(0.005)
        else:
            got.append(json.loads(sample.payload.to_bytes()))
    return got


def test_alarms_go_out_at_once_and_features_at_the_end_of_the_turn(net):
    monitor, observer = net
    alarms = observer.declare_subscriber(keys.alarm("*"), zenoh.handlers.FifoChannel(256))
    features = observer.declare_subscriber(keys.feature("*"), zenoh.handlers.FifoChannel(256))
    rng = np.random.default_rng(1)
    healthy = rng.normal(0.0, 0.078, LEARN * WINDOW).astype(np.float32)
    # Four times the healthy STD: every chart of the first phase II window is out of control.
    faulty = rng.normal(0.0, 0.312, WINDOW).astype(np.float32)
    monitor.stream("g1")
    # The observer's subscribers have reached the monitor's publishers (declared by stream()).
    matched = lambda: all(monitor.publisher(k).matching_status.matching for k in (keys.alarm("g1"), keys.feature("g1")))  # noqa: E731
    deadline = time.monotonic() + 30
    while not matched() and time.monotonic() < deadline:
        time.sleep(0.01)
    assert matched()
    monitor.take(chunks("g1", healthy), time.monotonic())
    monitor.send()
    assert [f["window_index"] for f in wait_for(features, LEARN)] == list(range(LEARN))

    monitor.take(chunks("g1", faulty, first=LEARN * WINDOW), time.monotonic())
    raised = wait_for(alarms, 3)
    assert sorted(a["chart"] for a in raised) == ["cusum", "ewma", "shewhart"]
    assert {a["window_index"] for a in raised} == {LEARN} and {a["transition"] for a in raised} == {"raised"}
    # The window's feature is not put before the end of the turn, whatever the network's speed.
    assert features.try_recv() is None
    monitor.send()
    (feature,) = wait_for(features, 1)
    assert feature["window_index"] == LEARN and feature["values"]["std"] > 0.2
    assert monitor.streams["g1"].counters["alarms"] == 3


def test_routes_are_remembered_only_for_watched_gearboxes(net):
    monitor, _ = net
    status = keys.status("g2")
    assert monitor.route(status) is None and not monitor.remembers(status)  # g2 not seen yet
    topic, stream = monitor.route(keys.accel("g2"))
    assert topic == "accel" and stream is monitor.streams["g2"]
    assert monitor.route(keys.accel("g2")) == (topic, stream)
    # Now that g2 exists, its status is routed to its stream.
    assert monitor.route(status) == ("status", stream)
    # Another node's output on a watched key: ignored, and remembered as such.
    assert monitor.route(keys.feature("g2")) is None and monitor.remembers(keys.feature("g2"))
    # An invalid gearbox id is counted each time it comes, never remembered.
    bad = f"{keys.ROOT}/bad id/accel"
    assert monitor.route(bad) is None and monitor.route(bad) is None
    assert monitor.ignored_keys == 2 and not monitor.remembers(bad)
    assert set(monitor.streams) == {"g2"}


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_a_non_finite_sample_anywhere_rejects_the_chunk(net, bad):
    monitor, _ = net
    stream = monitor.stream("g3")
    x = np.random.default_rng(2).normal(0.0, 0.078, 308).astype(np.float32)
    for position in (0, 1, 154, 306, 307):
        y = x.copy()
        y[position] = bad
        with np.errstate(invalid="ignore"):  # as MonitorNode.take does around its batch
            stream.accept_accel(accel_chunk.encode(0, FS, 0.0, y))
    assert stream.counters["rejected_non_finite"] == 5 and stream.counters["chunks"] == 0
    # Huge but finite samples are data (a saturated sensor), not a fault of the payload.
    huge = np.full(308, np.finfo(np.float32).max, dtype=np.float32)
    huge[::2] *= -1
    stream.accept_accel(accel_chunk.encode(0, FS, 0.0, huge))
    assert stream.counters["chunks"] == 1 and stream.counters["rejected"] == 5


def test_long_lived_objects_are_frozen_a_second_after_the_last_new_gearbox(net):
    monitor, _ = net
    frozen = gc.get_freeze_count()
    try:
        monitor.stream("g4")
        created = time.monotonic()
        monitor.freeze(created + 0.5)
        assert gc.get_freeze_count() == frozen
        monitor.freeze(created + 1.0)
        assert gc.get_freeze_count() > frozen
        after = gc.get_freeze_count()
        monitor.freeze(created + 5.0)  # nothing new since: nothing to do
        assert gc.get_freeze_count() == after
    finally:
        gc.unfreeze()
