"""Realism beyond the paper: the smooth (potential-energy) crack, the anti-alias filter on a finer
model step, speed fluctuation, tach offset and jitter, coloured noise. Defaults are the paper's
stream to the bit; blocks of any sizes equal one long run with every option on."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gearmodel.crack_stiffness import crack_depth, smooth_crack_loss
from gearmodel.gearbox import Gearbox
from gearmodel.measurement import ColouredNoise, MeasurementChain
from gearmodel.mesh_stiffness import mesh_stiffness
from gearmodel.parameters import GearParameters
from gearmodel.simulation import simulate

QUICK = GearParameters(transient_s=0.01)
FIELDS = ("t", "signal", "clean", "acceleration", "mesh_stiffness", "tach_indices")
EVERYTHING = dict(
    crack=0.05, noise_var=0.001, seed=7, crack_profile="smooth", speed_fluctuation=0.005, fluctuation_hz=3.0,
    chain=MeasurementChain(antialias_hz=9000.0, tach_offset=2.5, tach_jitter=1.0, noise_colour="pink"),
)


def concat(blocks, field):
    return np.concatenate([getattr(b, field) for b in blocks])


def test_the_options_at_their_defaults_are_the_papers_stream_to_the_bit():
    paper = Gearbox(QUICK, crack=0.05, noise_var=0.001, seed=2).generate(3000)
    same = Gearbox(QUICK, crack=0.05, noise_var=0.001, seed=2, crack_profile="step", speed_fluctuation=0.0,
                   chain=MeasurementChain()).generate(3000)
    for field in FIELDS:
        assert np.array_equal(getattr(paper, field), getattr(same, field)), field


@settings(max_examples=8, deadline=None)
@given(sizes=st.lists(st.integers(0, 1500), min_size=1, max_size=6))
def test_blocks_of_any_sizes_equal_one_long_run_with_every_option(sizes):
    one = Gearbox(QUICK, **EVERYTHING).generate(sum(sizes))
    gb = Gearbox(QUICK, **EVERYTHING)
    blocks = [gb.generate(n) for n in sizes]
    for field in FIELDS:
        assert np.array_equal(concat(blocks, field), getattr(one, field)), field
    assert [b.start_index for b in blocks] == list(np.cumsum([0] + sizes[:-1]))


@pytest.mark.parametrize("colour", ["band", "white"])
def test_blocks_with_band_or_white_noise_and_a_mid_stream_crack(colour):
    kw = dict(EVERYTHING, crack=0.0, chain=MeasurementChain(antialias_hz=5000.0, antialias_order=6, oversample=2,
                                                            tach_offset=700.0, noise_colour=colour))
    one = Gearbox(QUICK, **kw)
    a = [one.generate(2000)]
    one.crack = 0.1
    a.append(one.generate(3000))
    gb = Gearbox(QUICK, **kw)
    b = [gb.generate(n) for n in (1, 1999)]
    gb.crack = 0.1
    b += [gb.generate(n) for n in (1499, 1501)]
    for field in FIELDS:
        assert np.array_equal(concat(a, field), concat(b, field)), field


def test_smooth_crack_peaks_at_the_crack_and_has_no_jump():
    p = GearParameters()
    eps, w = p.contact_ratio, p.ramp_fraction
    u = np.linspace(0.0, p.z1, 140001)
    for crack in (0.01, 0.05, 0.10):
        loss = smooth_crack_loss(u, p, crack)
        assert loss.max() == pytest.approx(crack, rel=1e-3)  # a grid of 1e-4 mesh period misses the exact peak
        tooth_u = np.where(u > p.z1 - w, u - p.z1, u)
        assert np.all(loss[(tooth_u < -w / 2) | (tooth_u > eps + w / 2)] == 0.0)  # only while the tooth meshes
        # Largest towards the tip, small near the root (the bending arm grows along the path).
        assert np.argmax(loss) > np.searchsorted(u, 1.0) and loss[np.searchsorted(u, 0.25)] < 0.1 * crack
        k = mesh_stiffness(u, p, crack, profile="smooth")
        healthy = mesh_stiffness(u, p, 0.0)
        # No step: the largest change between neighbours is the healthy trapezoid's ramp, not a crack edge.
        assert np.max(np.abs(np.diff(k))) <= 1.05 * np.max(np.abs(np.diff(healthy)))
        assert np.array_equal(mesh_stiffness(u, p, crack, side="left", profile="smooth"), k)
    depths = [crack_depth(p, c) for c in (0.01, 0.05, 0.10)]
    assert 0 < depths[0] < depths[1] < depths[2] < 0.0095  # deeper cracks, all under the module


def test_smooth_crack_beyond_the_sections_reach_is_a_clear_error():
    with pytest.raises(ValueError, match="beyond the smooth profile"):
        smooth_crack_loss(np.zeros(1), GearParameters(), 0.9)


def test_periodic_path_agrees_with_time_stepping_under_the_measurement_chain():
    chain = MeasurementChain(antialias_hz=10000.0, tach_offset=3.0, tach_jitter=0.7, noise_colour="band")
    kw = dict(crack=0.05, duration=0.2, noise_var=0.001, seed=4, crack_profile="smooth", chain=chain)
    stepped, periodic = simulate(**kw), simulate(method="periodic", **kw)
    scale = np.max(np.abs(periodic.clean))
    assert np.max(np.abs(stepped.clean - periodic.clean)) < 1e-6 * scale
    assert np.array_equal(stepped.tach_indices, periodic.tach_indices)
    assert np.allclose(stepped.signal - stepped.clean, periodic.signal - periodic.clean, rtol=0, atol=1e-15)


def test_antialias_filter_removes_the_band_above_its_cut_off_and_delays_the_signal():
    plain = simulate(crack=0.0, duration=0.2, method="periodic").clean
    fine = simulate(crack=0.0, duration=0.2, method="periodic", params=GearParameters(fs=4 * 30800.0)).clean
    filtered = simulate(crack=0.0, duration=0.2, method="periodic",
                        chain=MeasurementChain(antialias_hz=5000.0, antialias_order=4)).clean

    def amplitudes(x, fs, hz):
        spec = np.abs(np.fft.rfft(x)) * 2 / x.size
        return spec[np.rint(np.asarray(hz) * x.size / fs).astype(int)]

    high = [308.0 * h for h in range(33, 50)]  # 10.2 to 15.1 kHz, beyond twice the cut-off
    # A 4-pole Butterworth passes < (1/2)^4 of the amplitude beyond twice its cut-off.
    assert np.all(amplitudes(filtered, 30800, high) < 2 ** -4 * amplitudes(fine, 4 * 30800, high))
    # Well below it the mesh harmonics are the converged ones (the model's 4x finer step, unaliased).
    low = [308.0, 924.0, 1540.0]
    truth = amplitudes(fine, 4 * 30800, low)
    assert np.all(np.abs(amplitudes(filtered, 30800, low) / truth - 1) < 0.005)
    # Sampled directly, as in the paper, what lies above the Nyquist folds back (30 800 Hz is 100 f_m,
    # so onto mesh harmonics): the paper's samples carry power there, the filtered ones almost none.
    assert amplitudes(plain, 30800, high).sum() > 16 * amplitudes(filtered, 30800, high).sum()
    # Causal: the output lags the converged signal (by the filter's group delay, tens of microseconds).
    lag = np.argmax([np.dot(np.roll(fine[::4], s), filtered) for s in range(6)])
    assert lag >= 1


def test_tach_offset_and_jitter():
    def pulses(**chain):
        return simulate(crack=0.0, duration=3.0, method="periodic", seed=5, chain=MeasurementChain(**chain)).tach_indices

    base = pulses()
    assert np.array_equal(pulses(tach_offset=2.0), base + 2)
    assert np.array_equal(pulses(tach_offset=2.4), base + 3)  # the first sample at or after the pulse
    jittered = pulses(tach_offset=200.0, tach_jitter=3.0)
    err = jittered - (base + 200)
    assert abs(err.std() - 3.0) < 0.8 and abs(err.mean() - 0.5) < 1.5  # rounding up adds half a sample


def test_speed_fluctuation_moves_the_revolution_period():
    a, hz = 0.01, 2.0
    block = Gearbox(QUICK, speed_fluctuation=a, fluctuation_hz=hz).generate(int(30800 * 2))
    periods = np.diff(block.tach_indices)
    t = block.tach_indices / 30800.0

    def turns(t):  # integral of 22 (1 + a sin(2 pi hz t)) dt
        return 22.0 * (t - a / (2 * np.pi * hz) * np.cos(2 * np.pi * hz * t))

    # Between pulses exactly one revolution, up to the pulses' rounding to whole samples.
    assert np.max(np.abs(np.diff(turns(t)) - 1.0)) < 1.0 / 1400
    assert periods.max() - periods.min() >= 25  # +-1 % of 1400 samples
    assert Gearbox(QUICK, speed_fluctuation=0.0).generate(2800).tach_indices.tolist() == [0, 1400]


@pytest.mark.parametrize("colour", ["pink", "band"])
def test_coloured_noise_keeps_the_variance_and_has_its_colour(colour):
    noise = ColouredNoise(0.002, 3, colour, 30800.0, (2000.0, 5000.0))
    x = noise.draw(1 << 18)
    assert np.var(x) == pytest.approx(0.002, rel=0.1)
    spec = np.abs(np.fft.rfft(x)) ** 2
    f = np.fft.rfftfreq(x.size, 1 / 30800.0)

    def density(lo, hi):
        return spec[(f >= lo) & (f < hi)].mean()

    if colour == "pink":  # -10 dB a decade: 100-200 Hz has ~10x the density of 1-2 kHz
        assert 6 < density(100, 200) / density(1000, 2000) < 16
    else:
        assert density(3000, 4000) > 30 * density(100, 500) and density(3000, 4000) > 30 * density(10000, 15000)
    again = ColouredNoise(0.002, 3, colour, 30800.0, (2000.0, 5000.0))
    assert np.array_equal(np.concatenate([again.draw(1000), again.draw((1 << 18) - 1000)]), x)


@pytest.mark.parametrize("chain, message", [
    (MeasurementChain(antialias_hz=16000.0), "antialias cut-off"),
    (MeasurementChain(tach_offset=-1.0), "tach offset"),
    (MeasurementChain(tach_offset=1400.0), "tach offset"),
    (MeasurementChain(tach_jitter=math.nan), "tach jitter"),
    (MeasurementChain(noise_colour="brown"), "noise colour"),
])
def test_bad_chain_settings_are_clear_errors(chain, message):
    with pytest.raises(ValueError, match=message):
        Gearbox(QUICK, chain=chain)


def test_bad_fluctuation_and_profile_are_clear_errors():
    with pytest.raises(ValueError, match="speed fluctuation"):
        Gearbox(QUICK, speed_fluctuation=1.5)
    with pytest.raises(ValueError, match="fluctuation frequency"):
        Gearbox(QUICK, speed_fluctuation=0.01, fluctuation_hz=0.0)
    with pytest.raises(ValueError, match="crack profile"):
        Gearbox(QUICK, crack_profile="ramp")
