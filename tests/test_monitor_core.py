"""ConditionMonitor: incremental equals batch, chunked equals whole, gaps and rejections, alarm
transitions, golden detection indices on a seeded stream, exact state round trip, tooth_residual."""

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from diagnostics.baseline import Baseline, design_baseline
from diagnostics.charts import CusumChart, EwmaChart, ShewhartChart
from diagnostics.features import FEATURES
from diagnostics.monitor import (
    AlarmEvent,
    BaselineEvent,
    ChartEvent,
    ConditionMonitor,
    FeatureEvent,
    GapEvent,
    MonitorConfig,
    RejectEvent,
)

REV = 1400  # samples per pinion revolution at 22 Hz and 30.8 kHz
WINDOW = 2 * REV


def _stream(windows, onset=None, change=0.0, noise=0.3, seed=0, sector=3):
    """A pinion-synchronous signal: mesh harmonics, a tooth-to-tooth pattern, white noise.

    From window ``onset`` on, tooth sector ``sector``'s response is ``change`` (relative) stronger
    in every revolution (a small deterministic change, as a stiffness loss gives). Returns the
    samples and the tach pulse indices (one per revolution, at its first sample).
    """
    phi = np.arange(REV) / REV
    revolution = (
        np.cos(2 * np.pi * 14 * phi)
        + 0.4 * np.cos(2 * np.pi * 28 * phi + 0.7)
        + 0.1 * np.cos(2 * np.pi * 3 * phi)
        + 0.05 * np.cos(2 * np.pi * 17 * phi + 0.2)
    )
    n_rev = 2 * windows
    x = np.tile(revolution, n_rev)
    if onset is not None:
        faulty = revolution.copy()
        faulty[sector * 100 : (sector + 1) * 100] *= 1 + change
        x[onset * WINDOW :] = np.tile(faulty, n_rev - 2 * onset)
    x = x + noise * np.random.default_rng(seed).standard_normal(len(x))
    return x, np.arange(0, len(x), REV, dtype=np.int64)


def _push_in_chunks(monitor, x, pulses, sizes, first=0):
    events, position, i = [], 0, 0
    while position < len(x):
        end = min(position + sizes[i % len(sizes)], len(x))
        tach = pulses[(pulses >= first + position) & (pulses < first + end)]
        events += monitor.push(first + position, x[position:end], tach)
        position, i = end, i + 1
    return events


def _of(events, kind):
    return [e for e in events if isinstance(e, kind)]


def _same(a, b):
    """Events equal to the bit (NaN feature values compare equal to NaN)."""
    return json.dumps([repr(e) for e in a]) == json.dumps([repr(e) for e in b])


SYNCHRONOUS = MonitorConfig(
    features=["std", "kurtosis", "fm0", "fm4", "m6a", "na4", "energy_ratio", "sideband_energy_ratio", "tooth_residual"],
    learn_windows=10,
)


def test_incremental_equals_batch_for_the_papers_std_design():
    """Phase I on 30 windows then Shewhart/EWMA/CUSUM, against the same objects used in batch."""
    x, pulses = _stream(60, onset=40, change=0.15, seed=1)
    events = ConditionMonitor(MonitorConfig()).push(0, x, pulses)
    std = np.array([FEATURES["std"](w) for w in x.reshape(60, WINDOW)])
    assert [e.values["std"] for e in _of(events, FeatureEvent)] == std.tolist()
    baseline = design_baseline(std[:30], feature="std")
    assert _of(events, BaselineEvent)[0].baseline == baseline
    assert _of(events, BaselineEvent)[0].window_index == 29
    charts = {
        "shewhart": ShewhartChart(baseline.mu0, baseline.sigma, K=3.0),
        "ewma": EwmaChart(baseline.mu0, baseline.sigma, lam=0.2, L=3.0, limits="exact"),
        "cusum": CusumChart(baseline.mu0, baseline.sigma, k=0.5, h=5.0),
    }
    expected = [(w, name, chart.update(std[w])) for w in range(30, 60) for name, chart in charts.items()]
    got = [(e.window_index, e.chart, e.point) for e in _of(events, ChartEvent)]
    assert got == expected


def test_incremental_equals_batch_for_the_synchronous_features():
    """At constant speed a revolution is 1 400 samples: the batch TSA is a reshape, no resampling."""
    from diagnostics.indicators import GEAR_INDICATORS, residual_variance, tooth_sector_projection
    from diagnostics.synchronous import decompose

    x, pulses = _stream(16, onset=12, change=0.05, seed=3)
    events = ConditionMonitor(SYNCHRONOUS).push(0, x, pulses)
    values = [e.values for e in _of(events, FeatureEvent)]
    tsas = x.reshape(16, 2, REV).mean(axis=1)
    signals = [decompose(t, 14) for t in tsas]
    variances = np.cumsum([residual_variance(s) for s in signals]) / np.arange(1, 17)
    reference = tsas[:10].mean(axis=0)
    for k, (v, s) in enumerate(zip(values, signals)):
        for name in ("fm0", "fm4", "m6a", "energy_ratio", "sideband_energy_ratio"):
            assert v[name] == pytest.approx(GEAR_INDICATORS[name](s), rel=1e-12)
        assert v["na4"] == pytest.approx(GEAR_INDICATORS["na4"](s, variances[k]), rel=1e-12)
        if k >= 10:  # phase II: against the mean TSA of the phase I windows
            p = tooth_sector_projection(tsas[k], reference, 14)
            assert v["tooth_residual.03"] == pytest.approx(p[3], rel=1e-9, abs=1e-15)


def test_na4_is_learned_against_the_whole_phase_one_denominator():
    """Phase I's NA4 values are emitted with the running denominator (the definition), but the
    baseline learns each against the mean residual variance of the whole phase I, the one phase II
    starts with: a first window of louder noise must not bias the learned centre line."""
    from diagnostics.indicators import GEAR_INDICATORS, residual_variance
    from diagnostics.synchronous import decompose

    x, pulses = _stream(16, onset=16, change=0.0, seed=4)
    x[:WINDOW] *= 1.6  # the first window's residual variance 2.6 x the others'
    config = MonitorConfig(features=["na4"], learn_windows=10)
    events = ConditionMonitor(config).push(0, x, pulses)
    signals = [decompose(t, 14) for t in x.reshape(16, 2, REV).mean(axis=1)]
    variances = np.array([residual_variance(s) for s in signals])
    running = np.cumsum(variances) / np.arange(1, 17)
    emitted = [e.values["na4"] for e in _of(events, FeatureEvent)]
    assert emitted == pytest.approx([GEAR_INDICATORS["na4"](s, v) for s, v in zip(signals, running)], rel=1e-12)
    learned = [GEAR_INDICATORS["na4"](s, running[9]) for s in signals[:10]]
    baseline = _of(events, BaselineEvent)[0].baseline.features["na4"]
    expected = design_baseline(learned, feature="na4").features["na4"]
    assert (baseline.mu0, baseline.sigma) == pytest.approx((expected.mu0, expected.sigma), rel=1e-12)
    assert baseline.mu0 > np.mean(emitted[:10])  # the running denominators had learned it low


def test_na4_phase_one_survives_a_state_round_trip():
    x, pulses = _stream(16, onset=16, change=0.0, seed=4)
    config = MonitorConfig(features=["na4"], learn_windows=10)
    whole = ConditionMonitor(config)
    whole.push(0, x, pulses)
    half = ConditionMonitor(config)
    half.push(0, x[: 5 * WINDOW], pulses[pulses < 5 * WINDOW])
    restored = ConditionMonitor.from_state(json.loads(json.dumps(half.state())))
    restored.push(5 * WINDOW, x[5 * WINDOW:], pulses[pulses >= 5 * WINDOW])
    assert restored.baseline == whole.baseline


def test_golden_detection_indices_on_a_seeded_stream_with_a_known_onset():
    """A 15 % stronger response of one tooth sector from window 50 (seed 2): golden transitions."""
    x, pulses = _stream(80, onset=50, change=0.15, seed=2)
    events = ConditionMonitor(MonitorConfig()).push(0, x, pulses)
    alarms = [(a.chart, a.window_index, a.transition, a.direction) for a in _of(events, AlarmEvent)]
    assert alarms == [  # golden (seed 2); the X-bar chart misses this small shift, as in the paper
        ("ewma", 59, "raised", "above"),
        ("cusum", 59, "raised", "above"),
        ("ewma", 60, "cleared", "above"),
        ("cusum", 61, "cleared", "above"),
        ("cusum", 62, "raised", "above"),
        ("ewma", 64, "raised", "above"),
    ]
    for a in _of(events, AlarmEvent):
        assert a.severity == ("alarm" if a.transition == "raised" else "warning")
        assert (a.start_sample, a.end_sample) == (a.window_index * WINDOW, (a.window_index + 1) * WINDOW)


@settings(max_examples=25)
@given(sizes=st.lists(st.integers(1, 9000), min_size=1, max_size=6))
def test_chunked_equals_whole(sizes):
    x, pulses = _stream(16, onset=12, change=0.05, seed=3)
    whole = ConditionMonitor(SYNCHRONOUS).push(0, x, pulses)
    chunked = _push_in_chunks(ConditionMonitor(SYNCHRONOUS), x, pulses, sizes)
    assert _same(whole, chunked)
    assert len(_of(whole, FeatureEvent)) == 16 and len(_of(whole, BaselineEvent)) == 1


def test_state_round_trip_continues_to_the_bit():
    config = MonitorConfig(
        features=[*SYNCHRONOUS.features, "crack_signature"], learn_windows=10, tsa_revolutions=6,
        signature=_burst(0).tolist(),
    )
    x, pulses = _stream(24, onset=16, change=0.05, seed=4)
    reference = _push_in_chunks(ConditionMonitor(config), x, pulses, [1000])
    # Stop mid-window in phase I and again mid-window in phase II; restart from JSON each time.
    for cut in (7 * WINDOW + 333, 13 * WINDOW + 1777):
        first = ConditionMonitor(config)
        before = _push_in_chunks(first, x[:cut], pulses[pulses < cut], [1000])
        restored = ConditionMonitor.from_state(json.loads(json.dumps(first.state())))
        assert restored.phase == first.phase and restored.counters == first.counters
        after = _push_in_chunks(restored, x[cut:], pulses[pulses >= cut], [1000], first=cut)
        assert _same(reference, before + after)


def test_fresh_monitor_replays_with_the_learned_design():
    x, pulses = _stream(16, onset=12, change=0.05, seed=3)
    learned = ConditionMonitor(SYNCHRONOUS)
    learned.push(0, x, pulses)
    replay = ConditionMonitor.from_state(json.loads(json.dumps(learned.state()))).fresh()
    assert replay.phase == "monitoring" and replay.counters["windows"] == 0
    events = replay.push(0, x, pulses)
    reference = ConditionMonitor(SYNCHRONOUS, learned.baseline, learned.reference_tsa).push(0, x, pulses)
    assert _same(events, reference)
    assert all(math.isfinite(e.values["tooth_residual.03"]) for e in _of(events, FeatureEvent))


def test_a_gap_drops_the_partial_window_and_is_reported():
    x, pulses = _stream(5)
    m = ConditionMonitor(MonitorConfig(learn_windows=2))
    m.push(0, x[:4000], pulses[pulses < 4000])
    events = m.push(4500, x[4500:], pulses[pulses >= 4500])
    assert events[0] == GapEvent(expected_index=4000, got_index=4500, dropped=1200)
    assert [e.start_sample for e in _of(events, FeatureEvent)] == [4500, 7300, 10100]
    assert m.counters["gaps"] == 1 and m.counters["dropped_samples"] == 1200


@pytest.mark.parametrize(
    "first, samples, tach, reason",
    [
        (2800, np.r_[np.zeros(10), np.nan, np.zeros(10)], None, "non-finite"),
        (2800, np.r_[np.zeros(10), np.inf], None, "non-finite"),
        (2800, np.zeros((4, 5)), None, "shape"),
        (2800, np.array(["a", "b"]), None, "dtype"),
        (2800, np.zeros(4, dtype=complex), None, "dtype"),
        (-1, np.zeros(4), None, "index"),
        (2.5, np.zeros(4), None, "index"),
        (2800, np.zeros(4), np.array([0.5]), "tach"),
    ],
)
def test_bad_chunks_are_rejected_counted_and_never_enter_a_window(first, samples, tach, reason):
    x, _ = _stream(2)
    m = ConditionMonitor(MonitorConfig(learn_windows=2))
    m.push(0, x[:WINDOW])
    (event,) = m.push(first, samples, tach)
    assert isinstance(event, RejectEvent) and event.reason == reason and event.detail
    assert m.counters["rejected"] == 1 and m.counters["rejected_samples"] == np.asarray(samples).size
    assert m.next_index == WINDOW and m.counters["windows"] == 1
    events = m.push(WINDOW, x[WINDOW:])  # the stream resumes where it stood
    assert [e.start_sample for e in _of(events, FeatureEvent)] == [WINDOW]


@settings(max_examples=30)
@given(
    values=st.lists(
        st.one_of(st.floats(allow_nan=False, allow_infinity=False), st.sampled_from([0.0, 1e300, -1e-300])),
        min_size=1,
        max_size=50,
    ),
    repeat=st.integers(1, 150),
    sizes=st.lists(st.integers(1, 5000), min_size=1, max_size=4),
)
def test_any_finite_data_never_raises(values, repeat, sizes):
    """Stuck, saturated or wild (but finite) data: features may be NaN or inf, the monitor goes on."""
    x = np.resize(np.array(values), len(values) * repeat * 3)
    pulses = np.arange(0, len(x), 700, dtype=np.int64)
    config = MonitorConfig(window=300, features=["std", "kurtosis", "crest_factor", "fm4", "na4"], learn_windows=2,
                           points_per_revolution=280)
    m = ConditionMonitor(config)
    events = _push_in_chunks(m, x, pulses, sizes)
    assert m.counters["windows"] == len(x) // 300 == len(_of(events, FeatureEvent))
    for e in _of(events, ChartEvent):
        assert math.isfinite(e.point.x)


def test_synchronous_features_hold_when_a_window_has_fewer_than_two_revolutions():
    """At 20 -> 18 Hz a 2 800-sample window holds 1.6-1.8 revolutions, sometimes no whole one
    between its own samples; revolutions crossing a window boundary count in the window they end in,
    so every window after the first has a TSA, and a pure mesh tone keeps FM0 = 2."""
    fs, n = 30800.0, 2800 * 20
    t = np.arange(n) / fs
    theta = 20.0 * t - 0.5 * (2.0 / (n / fs)) * t**2  # shaft angle, revolutions
    pulses = np.searchsorted(theta, np.arange(0, int(theta[-1]) + 1)).astype(np.int64)
    x = np.cos(2 * np.pi * 14 * theta)
    config = MonitorConfig(features=["fm0"], learn_windows=5, charts=[{"chart": "shewhart"}])
    events = _push_in_chunks(ConditionMonitor(config), x, pulses, [1234])
    fm0 = np.array([e.values["fm0"] for e in _of(events, FeatureEvent)])
    assert np.all(np.isfinite(fm0[1:]))
    assert np.allclose(fm0[1:], 2.0, rtol=0.01)


def test_a_given_baseline_monitors_from_the_first_window():
    x, pulses = _stream(3)
    m = ConditionMonitor(MonitorConfig(), baseline=Baseline.given(0.0, 1.0))
    assert m.phase == "monitoring"
    events = m.push(0, x, pulses)
    assert len(_of(events, ChartEvent)) == 9 and not _of(events, BaselineEvent)


def test_synchronous_features_without_a_tach_are_nan_and_not_charted():
    x, _ = _stream(6)
    m = ConditionMonitor(MonitorConfig(features=["std", "fm4"], learn_windows=3, tach="channel"))
    events = m.push(0, x)
    assert all(math.isnan(e.values["fm4"]) for e in _of(events, FeatureEvent))
    assert "fm4" in _of(events, BaselineEvent)[0].missing
    assert {e.feature for e in _of(events, ChartEvent)} == {"std"}


def test_tooth_residual_responds_linearly_to_a_small_deterministic_change():
    """Same noise, changes 0, 1 % and 2 %: the faulty sector moves by the change, linearly."""
    config = MonitorConfig(features=["std", "tooth_residual"], learn_windows=30, charts=[{"chart": "ewma"}])
    runs = {}
    for change in (0.0, 0.01, 0.02):
        x, pulses = _stream(60, onset=30, change=change, noise=0.3, seed=5)
        events = ConditionMonitor(config).push(0, x, pulses)
        runs[change] = np.array(
            [list(e.values.values()) for e in _of(events, FeatureEvent) if e.phase == "monitoring"]
        )
    names = config.feature_names
    faulty, other = names.index("tooth_residual.03"), names.index("tooth_residual.08")
    one, two = runs[0.01] - runs[0.0], runs[0.02] - runs[0.0]
    teeth = slice(names.index("tooth_residual.00"), None)
    assert np.allclose(two[:, teeth], 2 * one[:, teeth], rtol=1e-9, atol=1e-12)  # linear, window by window
    assert np.allclose(one[:, faulty], 0.01, rtol=0.02)  # the relative change of that sector
    assert np.all(np.abs(one[:, other]) < 1e-12)  # the other sectors do not move
    # STD, quadratic in the signal, responds too, but not in proportion.
    std = names.index("std")
    assert not np.allclose(two[:, std], 2 * one[:, std], rtol=1e-6)


def _burst(sector):
    """A short ringing burst in a tooth sector, orthogonal to the mesh pattern (what a crack adds)."""
    g = np.zeros(REV)
    t = np.arange(100)
    g[sector * 100 : (sector + 1) * 100] = np.exp(-t / 25.0) * np.sin(2 * np.pi * t / 9.0)
    return g


def test_crack_signature_finds_a_change_that_std_cannot_see():
    """A burst of amplitude 0.3 on one tooth, under noise 0.3: the matched filter sees it at first
    order, STD only through its square."""
    config = MonitorConfig(
        features=["std", "crack_signature"], learn_windows=30, charts=[{"chart": "ewma"}], signature=_burst(0).tolist()
    )
    x, pulses = _stream(70, noise=0.3, seed=9)
    x[30 * WINDOW :] += 0.3 * np.tile(_burst(3), 80)  # windows 30.. (two revolutions each)
    m = ConditionMonitor(config)
    events = m.push(0, x, pulses)
    phase2 = [e.values for e in _of(events, FeatureEvent) if e.phase == "monitoring"]

    def shift(feature):
        """Mean phase II shift in units of the phase I sigma."""
        fb = m.baseline[feature]
        return (np.mean([v[feature] for v in phase2]) - fb.mu0) / fb.sigma

    estimate = np.mean([v["crack_signature.03"] for v in phase2])
    spread = m.baseline["crack_signature.03"].sigma / np.sqrt(len(phase2))
    assert abs(estimate - 0.3) < 4 * spread  # the burst's amplitude, in the signature's units
    assert shift("crack_signature.03") > 2.0 and abs(shift("std")) < 0.5
    first = [a for a in _of(events, AlarmEvent) if a.feature == "crack_signature.03"][0]
    assert first.transition == "raised" and first.window_index <= 33
    with pytest.raises(ValueError, match="signature"):
        MonitorConfig(features=["crack_signature"])
    with pytest.raises(ValueError, match="signature"):
        MonitorConfig(features=["crack_signature"], signature=[0.0] * REV)


def test_phase_one_tooth_residual_spread_matches_phase_two():
    """Leave-one-out: the phase I values are as spread as the new windows' (no in-sample shrink)."""
    config = MonitorConfig(features=["tooth_residual"], learn_windows=40, charts=[{"chart": "shewhart"}])
    x, pulses = _stream(440, seed=6)
    m = ConditionMonitor(config)
    events = m.push(0, x, pulses)
    sigma_phase1 = np.array([fb.sigma for fb in m.baseline.features.values()])
    phase2 = np.array([list(e.values.values()) for e in _of(events, FeatureEvent) if e.phase == "monitoring"])
    ratio = phase2.std(axis=0, ddof=1) / sigma_phase1
    # sigma from 40 values has a relative standard error of about 1/sqrt(78) = 11 %.
    assert abs(np.median(ratio) - 1.0) < 0.1


@pytest.mark.parametrize(
    "update, match",
    [
        ({"features": ["std", "no_such_feature"]}, "unknown feature"),
        ({"features": ["std", "std"]}, "twice"),
        ({"sidebands": 7}, "sidebands"),
        ({"learn_windows": 1}, "learn_windows"),
        ({"charts": [{"chart": "ewma", "lam": 1.5}]}, "lam"),
    ],
)
def test_bad_configuration_is_refused_naming_the_parameter(update, match):
    with pytest.raises(ValueError, match=match):
        MonitorConfig(**update)


def test_window_in_revolutions():
    assert MonitorConfig(revolutions=2, samples_per_revolution=1400).window == 2800
    # Rounded to whole samples when the rate is no multiple of the speed; the angle-domain points
    # default to the multiple of the teeth nearest a revolution's samples.
    odd = MonitorConfig(revolutions=2, sample_rate=25_000.0, shaft_hz=23.7, teeth=23)
    assert (odd.window, odd.points_per_revolution) == (2110, 1058)
    assert odd.geometry.window_revolutions == pytest.approx(2.0, rel=2e-4)
    assert MonitorConfig(charts=[{"chart": "ewma"}, {"chart": "ewma", "lam": 0.05}]).chart_labels == ["ewma", "ewma_2"]
