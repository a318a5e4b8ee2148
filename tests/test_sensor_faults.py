"""Sensor faults in the pure core: a dead sensor's data (flat line, stuck at a constant, saturated,
sparse huge spikes) is a sensor fault of the window, never a machine alarm, and never charted.

The healthy and cracked signals of the model, with and without measurement noise, must show none
(the impacts of a 90 % crack are hundreds of robust standard deviations high, but last several
samples)."""

from __future__ import annotations

import numpy as np
import pytest

from diagnostics.monitor import AlarmEvent, ChartEvent, ConditionMonitor, FeatureEvent, MonitorConfig, SensorFaultEvent
from diagnostics.sensor import SensorCheck, sensor_faults

WINDOW = 2800
CHECK = SensorCheck()
F32MAX = float(np.finfo(np.float32).max)


def healthy(n: int, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, 0.08, n).astype(np.float32).astype(np.float64)


def stuck_at(value: float):
    return lambda n, rng: np.full(n, value)


def saturated(n, rng):
    return np.where(rng.random(n) < 0.5, -F32MAX, F32MAX) * 0.9  # +/-3e38


def spiky(n, rng):
    """Two 1e6 spikes in every window, anywhere in it."""
    x = rng.normal(0.0, 0.08, n)
    for start in range(0, n, WINDOW):
        x[start + rng.choice(WINDOW, 2, replace=False)] = 1e6
    return x


def clipped_sine(n, rng):
    t = np.arange(n) / 30800.0
    return np.clip(0.3 * np.sin(2 * np.pi * 308 * t) + rng.normal(0, 0.01, n), -0.25, 0.25)


DEAD = {"stuck at 0": stuck_at(0.0), "stuck at 9.81": stuck_at(9.81), "saturated +/-3e38": saturated,
        "sparse 1e6 spikes": spiky, "clipped at 0.25": clipped_sine}


@pytest.mark.parametrize("kind", DEAD)
def test_each_dead_sensor_is_named(kind):
    x = DEAD[kind](WINDOW, np.random.default_rng(1))
    faults = sensor_faults(x, CHECK)
    expected = {"stuck at 0": "flat line", "stuck at 9.81": "flat line", "saturated +/-3e38": "clipping",
                "sparse 1e6 spikes": "spikes", "clipped at 0.25": "clipping"}[kind]
    assert faults and faults[0].startswith(expected), faults


def test_a_flat_line_says_its_value_and_the_checks_can_be_turned_off():
    assert sensor_faults(np.full(WINDOW, 9.81), CHECK) == (
        "flat line at 9.81 (2799 of 2799 steps zero, 2800 equal samples in a row)",)
    assert sensor_faults(np.full(WINDOW, 9.81), SensorCheck(enabled=False)) == ()


@pytest.mark.parametrize("value", [0.0, 9.81, 0.05])
@pytest.mark.parametrize("dead", [70, 500, 1300])
def test_a_sensor_dying_or_coming_back_part_way_through_a_window_is_a_flat_line(value, dead):
    x = healthy(WINDOW)
    dying, back = x.copy(), x.copy()
    dying[-dead:] = value  # stuck for the last `dead` samples of the window
    back[:dead] = value  # stuck until `dead` samples into it
    for y in (dying, back):
        (fault,) = sensor_faults(y, CHECK)
        assert fault.startswith(f"flat line at {value:.6g}") and f"{dead} equal samples in a row" in fault, fault


def test_short_runs_of_equal_samples_are_no_flat_line():
    x = healthy(WINDOW)
    x[100:160] = x[100]  # 60 equal samples: under flat_run
    assert sensor_faults(x, CHECK) == ()
    # A quantised sensor repeats values, but not 64 times in a row while the machine runs.
    assert sensor_faults(np.round(x / 0.01) * 0.01, CHECK) == ()


def test_spikes_are_counted_one_by_one_and_a_gravity_offset_changes_nothing():
    x = healthy(WINDOW) + 9.81
    assert sensor_faults(x, CHECK) == ()
    x[[0, 900, 2799]] = [1e6, -1e6, 5e5]  # at both edges too
    (fault,) = sensor_faults(x, CHECK)
    assert fault.startswith("spikes: 3 single samples")


@pytest.mark.parametrize(("crack", "noise_var", "dof"), [(0.0, 0.0, "y1"), (0.0, 0.001, "y1"), (0.3, 0.0, "y1"),
                                                        (0.5, 0.001, "x1"), (0.9, 0.0, "y1"), (0.9, 0.001, "z2")])
def test_the_models_signals_healthy_or_cracked_are_no_sensor_fault(crack, noise_var, dof):
    from gearmodel.gearbox import Gearbox

    x = Gearbox(crack=crack, noise_var=noise_var, seed=1, dof=dof).generate(20 * WINDOW).signal
    x = x.astype(np.float32).astype(np.float64)  # as the sensor's float32 chunks carry it
    faulty = [sensor_faults(x[i:i + WINDOW], CHECK) for i in range(0, len(x), WINDOW)]
    assert not any(faulty), [f for f in faulty if f][:1]


@pytest.mark.parametrize("kind", DEAD)
def test_a_sensor_dying_after_the_baseline_raises_no_machine_alarm(kind):
    learn = 10
    monitor = ConditionMonitor(MonitorConfig(learn_windows=learn, features=["std", "kurtosis", "peak"]))
    events = monitor.push(0, healthy(learn * WINDOW))
    assert monitor.phase == "monitoring" and not any(isinstance(e, AlarmEvent) for e in events)
    charted = sum(isinstance(e, ChartEvent) for e in events)
    dead = DEAD[kind](20 * WINDOW, np.random.default_rng(2))
    events = monitor.push(learn * WINDOW, dead)
    faults = [e for e in events if isinstance(e, SensorFaultEvent)]
    assert len(faults) == 20 and [f.window_index for f in faults] == list(range(learn, learn + 20))
    assert not any(isinstance(e, (AlarmEvent, ChartEvent)) for e in events)
    # Each faulty window still has its FeatureEvent, right after its fault, with no values.
    features = [e for e in events if isinstance(e, FeatureEvent)]
    assert len(features) == 20 and all(all(np.isnan(v) for v in f.values.values()) for f in features)
    assert monitor.counters["sensor_fault_windows"] == 20
    # The sensor comes back: charting resumes where it was, as if the dead windows never were.
    events = monitor.push(30 * WINDOW, healthy(5 * WINDOW, seed=3))
    reference = ConditionMonitor(monitor.config)
    reference.push(0, healthy(learn * WINDOW))
    expected = reference.push(learn * WINDOW, healthy(5 * WINDOW, seed=3))

    def points(evs):
        return [(e.feature, e.chart, e.point.statistic, e.point.out_of_control) for e in evs if isinstance(e, ChartEvent)]

    assert charted == 0 and len(points(events)) == 5 * 3 * 3 and points(events) == points(expected)


def test_dead_windows_in_phase_one_are_not_learned():
    monitor = ConditionMonitor(MonitorConfig(learn_windows=5))
    monitor.push(0, healthy(3 * WINDOW))
    monitor.push(3 * WINDOW, np.zeros(4 * WINDOW))  # stuck: 4 windows that must not count
    assert monitor.phase == "learning"
    events = monitor.push(7 * WINDOW, healthy(2 * WINDOW, seed=4))
    assert monitor.phase == "monitoring"
    # sigma is that of the 5 healthy windows, not pulled towards 0 by the stuck ones.
    reference = ConditionMonitor(MonitorConfig(learn_windows=5))
    reference.push(0, np.concatenate([healthy(3 * WINDOW), healthy(2 * WINDOW, seed=4)]))
    assert monitor.baseline == reference.baseline
    assert any(type(e).__name__ == "BaselineEvent" for e in events)


def test_the_sensor_check_round_trips_in_the_monitor_state():
    config = MonitorConfig(sensor=SensorCheck(spike_factor=50.0))
    monitor = ConditionMonitor(config)
    restored = ConditionMonitor.from_state(monitor.state())
    assert restored.config.sensor.spike_factor == 50.0
