"""The standby's copy of a gearbox and the takeover plan (services.group.handover), with real
monitor states from a GearboxStream fed the same chunks the node would get."""

import numpy as np

from diagnostics.monitor import ConditionMonitor
from schemas import accel_chunk
from schemas.messages import Alarm, FeatureSample, Tach
from services.settings import MonitorNodeConfig
from services.group.handover import StandbyCopy
from services.monitoring.stream import GearboxStream

FS, CHUNK = 30800.0, 308


def chunks(n, seed=0, gain_from=None):
    rng = np.random.default_rng(seed)
    for k in range(n):
        x = rng.normal(0, 0.078, CHUNK).astype(np.float32)
        if gain_from is not None and k >= gain_from:
            x *= 1.5
        yield accel_chunk.encode(k * CHUNK, FS, k * CHUNK / FS, x)


def stream():
    config = MonitorNodeConfig(learn=5, state_dir=None)
    return GearboxStream("gb-1", ConditionMonitor(config.monitor_config(sample_rate=FS)), "monitor-a")


def test_a_replica_lets_go_of_the_chunks_it_covers_and_the_takeover_replays_the_rest():
    owner, copy = stream(), StandbyCopy("gb-1")
    payloads = list(chunks(200))
    for k, p in enumerate(payloads):
        copy.keep("tach", Tach(gearbox="gb-1", sample_rate=FS, block_start_index=k * CHUNK,
                               block_end_index=(k + 1) * CHUNK, pulse_indices=[]).model_dump_json().encode(), k * 0.01)
        copy.keep("accel", p, float(k) * 0.01)
        owner.accept_accel(p)
        if k == 120:
            owner.flush()
            copy.keep_replica(owner.state().model_dump_json().encode(), owner.monitor.next_index)
    assert len(copy) == 2 * (200 - 121)  # the accel after the replica, each with its tach
    plan = copy.takeover()
    assert plan.state is not None and plan.missed_samples == 0 and plan.term == 1
    assert [t for t, _ in plan.replay][:2] == ["tach", "accel"]
    assert sum(t == "accel" for t, _ in plan.replay) == 200 - 121


def test_what_came_before_the_oldest_message_kept_is_counted_missed():
    owner, copy = stream(), StandbyCopy("gb-1", hold_s=0.5)
    for k, p in enumerate(chunks(100)):
        owner.accept_accel(p)
        if k == 10:
            owner.flush()
            copy.keep_replica(owner.state().model_dump_json().encode(), owner.monitor.next_index)
        copy.keep("accel", p, k * 0.01)  # wall time: only the last 0.5 s (50 chunks) kept
    plan = copy.takeover()
    assert copy.dropped == 100 - len(copy) - 10 > 0  # chunks 0-9 were let go by the replica itself
    first_kept = (100 - len(copy)) * CHUNK
    assert plan.missed_samples == first_kept - 11 * CHUNK > 0
    assert plan.missed_windows(2800) == -(-plan.missed_samples // 2800)


def test_what_the_previous_owner_published_is_not_published_again():
    copy = StandbyCopy("gb-1")
    raised = Alarm(gearbox="gb-1", chart="ewma", feature="std", window_index=40, window_start_s=3.6,
                   window_end_s=3.7, statistic=1, cl=0, ucl=0.5, direction="above", transition="raised",
                   severity="alarm", member="monitor-a", term=3)
    copy.keep("alarm", raised.model_dump_json().encode(), 0.0)
    copy.keep("alarm", b"not json", 0.0)
    copy.keep("feature", FeatureSample(gearbox="gb-1", window_index=42, window_start_index=42 * 2800,
                                       window_start_s=0, window_end_s=0, phase="monitoring",
                                       values={"std": 0.1}).model_dump_json().encode(), 0.0)
    plan = copy.takeover()
    assert plan.term == 4, "one more than the previous owner's"
    assert plan.published_window == 42
    assert plan.already_out("feature", 42) and not plan.already_out("feature", 43)
    again = raised.model_copy(update={"window_index": 44})
    assert plan.already_out("alarm", 40, raised), "the same transition"
    assert plan.already_out("alarm", 44, again), "raised twice in a row"
    cleared = raised.model_copy(update={"window_index": 45, "transition": "cleared", "severity": "warning"})
    assert not plan.already_out("alarm", 45, cleared)
    plan.published(cleared)
    assert plan.alarm_states() == {("std", "ewma"): False}
