"""Chart limits from healthy data (study.design): they reproduce the normal-theory limits when the
data are normal and the parameters known, and otherwise hold the ARL0 they are designed for, checked
by simulating monitors that estimate their own mean and SD from a short phase I, on normal and on
skewed data."""

import numpy as np
import pytest

from diagnostics import arl
from study import design


def restarting_upper_cusum_alarm_rate(make_values, learn: int, k: float, h: float, monitors: int, windows: int,
                                      seed: int) -> float:
    """Alarms per window of `monitors` upper CUSUMs (restart after a signal), each standardising
    by the mean and SD of its own `learn` phase I values."""
    rng = np.random.default_rng(seed)
    phase1 = make_values(rng, (monitors, learn))
    mu, sd = phase1.mean(axis=1), phase1.std(axis=1, ddof=1)
    c = np.zeros(monitors)
    alarms = 0
    for _ in range(windows):
        y = (make_values(rng, monitors) - mu) / sd
        c = np.maximum(0.0, c + y - k)
        hit = c > h
        alarms += int(hit.sum())
        c[hit] = 0.0
    return alarms / (monitors * windows)


def test_known_normal_parameters_give_the_normal_theory_limits():
    known = design.normal_shape(learn=10**6, draws=4)  # phase I so long that the estimates are exact
    h, reached = design.cusum_h(known, 0.5, 10000.0)
    assert reached == 10000.0
    # The Markov chain (100 states) against the diagnostics core's integral equation.
    assert h == pytest.approx(arl.solve_limit("cusum", 10000.0, k=0.5, sided="upper")[1], rel=0.005)
    assert design.shewhart_K(known, 370.398) == pytest.approx(3.0, rel=1e-3)


def test_the_shape_of_normal_data_is_normal_within_its_sampling_error():
    from scipy.special import ndtr

    n = 40000
    s = design.shape(np.random.default_rng(1).standard_normal(n), learn=100, draws=4)
    assert abs(s.skewness) < 0.05 and abs(s.excess_kurtosis) < 0.1
    # Kolmogorov-Smirnov distance of the smoothed CDF from the normal's, below the 1 % critical value.
    assert np.max(np.abs(s.cdf - ndtr(design.GRID))) < 1.63 / np.sqrt(n)


def test_a_short_phase_one_needs_wider_limits():
    h_known = arl.solve_limit("cusum", 10000.0, k=0.5, sided="upper")[1]
    h300, _ = design.cusum_h(design.normal_shape(300), 0.5, 10000.0)
    h50, _ = design.cusum_h(design.normal_shape(50), 0.5, 10000.0)
    assert h_known < h300 < h50


@pytest.mark.slow
@pytest.mark.parametrize("name, make", [
    ("normal", lambda rng, size: rng.standard_normal(size)),
    ("skewed", lambda rng, size: rng.gamma(4.0, size=size)),  # skewness 1
])
def test_the_designed_arl0_holds_for_monitors_with_a_short_phase_one(name, make):
    learn, arl0, k = 100, 200.0, 0.5
    shape = design.shape(make(np.random.default_rng(2), 50000), learn, draws=400, seed=3)
    h, _ = design.cusum_h(shape, k, arl0)
    rate = restarting_upper_cusum_alarm_rate(make, learn, k, h, monitors=2000, windows=1000, seed=4)
    # 2 000 monitors x 1 000 windows: about 10 000 alarms (2 % SE if they were independent; the
    # spread between the monitors' phase I makes it a few %), and 400 phase I draws in the design.
    assert 1.0 / rate == pytest.approx(arl0, rel=0.1)
    # Normal theory with known parameters alarms more often: by the phase I's error alone on normal
    # data, and by far more on skewed data.
    h_normal = arl.solve_limit("cusum", arl0, k=k, sided="upper")[1]
    naive = restarting_upper_cusum_alarm_rate(make, learn, k, h_normal, monitors=2000, windows=1000, seed=4)
    assert naive > (1.1 if name == "normal" else 1.5) * rate


def test_an_unreachable_arl0_is_reported_with_the_arl0_reached():
    rng = np.random.default_rng(5)
    x = np.where(rng.random(2000) < 0.01, 40.0, 0.0) + rng.standard_normal(2000)  # 1 % of windows far out
    h, reached = design.cusum_h(design.shape(x, learn=30, draws=30), 0.5, 10000.0, widest=16.0)
    assert h == 16.0 and reached < 10000.0


def test_a_design_set_smaller_than_the_phase_one_is_refused():
    with pytest.raises(ValueError, match="fewer than the phase I"):
        design.shape(np.zeros(20), learn=50)


def ar1(rng, monitors: int, length: int, phi: float) -> np.ndarray:
    """Stationary AR(1) series of unit variance, one per row."""
    x = np.empty((monitors, length))
    x[:, 0] = rng.standard_normal(monitors)
    e = rng.standard_normal((monitors, length)) * np.sqrt(1 - phi * phi)
    for t in range(1, length):
        x[:, t] = phi * x[:, t - 1] + e[:, t]
    return x


def test_the_block_length_follows_the_autocorrelation():
    rng = np.random.default_rng(6)
    assert design.block_length(rng.standard_normal(3000)) <= 2
    assert design.block_length(ar1(rng, 1, 3000, 0.5)[0]) >= 4
    assert design.block_length(ar1(rng, 1, 3000, 0.8)[0]) > design.block_length(ar1(rng, 1, 3000, 0.5)[0])


def test_the_bootstrap_of_independent_normal_data_gives_the_phase_one_corrected_limit():
    rng = np.random.default_rng(7)
    streams = [rng.standard_normal(600) for _ in range(10)]
    b = design.bootstrap_cusum_h(streams, 300, 0.5, 2000.0, monitors=1000, windows=4000, seed=8)
    h, _ = design.cusum_h(design.normal_shape(300, draws=400), 0.5, 2000.0)
    assert b.alarms == pytest.approx(2000, rel=0.01)
    # One fixed design set: 2 000 bootstrap alarms give the rate to 2 % (h to about 0.2); another
    # design set of the same size moves h by more (docs/study.md, Limits).
    assert b.h == pytest.approx(h, abs=0.35)


@pytest.mark.slow
def test_the_bootstrap_design_holds_the_arl0_of_autocorrelated_features():
    """Monitors on fresh AR(1) series (lag-1 correlation 0.5: the CUSUM adds runs up, the phase I
    mean is further off) hold the ARL0 the block bootstrap of ten short healthy streams designs;
    the design for independent windows alarms far more often."""
    learn, arl0, k, phi = 200, 500.0, 0.5, 0.5
    rng = np.random.default_rng(9)
    streams = list(ar1(rng, 10, 600, phi))
    b = design.bootstrap_cusum_h(streams, learn, k, arl0, monitors=1000, windows=2000, seed=10)

    def measured(h):
        x = ar1(np.random.default_rng(11), 2000, learn + 1500, phi)
        p1 = x[:, :learn]
        y = (x[:, learn:] - p1.mean(axis=1, keepdims=True)) / p1.std(axis=1, ddof=1, keepdims=True)
        return y.size / design.restarting_cusum_alarms(y, k, h)

    # 2 000 monitors x 1 500 windows: about 6 000 alarms; the design rests on 4 000 and on ten
    # healthy streams of 600 windows, whose own sampling error dominates.
    assert measured(b.h) == pytest.approx(arl0, rel=0.25)
    independent, _ = design.cusum_h(design.shape(np.concatenate(streams), learn, draws=400), k, arl0)
    assert measured(independent) < 0.5 * arl0
