"""Per-window cost of the features and of the ConditionMonitor, each beside its baseline.

Run: .venv/bin/python bench/features.py [--repeats 15] [--windows 200]
     .venv/bin/python bench/features.py --sensitivity   (feature shifts on the simulated gearbox)

Each case is timed ``repeats`` times over ``windows`` windows of 2 800 samples (two revolutions at
22 Hz, 30.8 kHz) with a tach pulse per revolution, interleaved with its baseline in the same run; the
report gives the median time per window, the spread (min..max over the repeats) and the ratio of the
medians. Targets (issue 3): STD + Shewhart + EWMA + CUSUM <= 50 us per window; the full indicator set
<= 1 ms per window.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

# One BLAS thread: the per-window work is small and threads only spin on a shared 2-core machine.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from diagnostics.baseline import Baseline  # noqa: E402
from diagnostics.charts import CusumChart, EwmaChart, ShewhartChart  # noqa: E402
from diagnostics.features import FEATURES  # noqa: E402
from diagnostics.indicators import GEAR_INDICATORS, tooth_sector_projection  # noqa: E402
from diagnostics.monitor import ConditionMonitor, MonitorConfig, tooth_feature_names  # noqa: E402
from diagnostics.sensor import SensorCheck  # noqa: E402
from diagnostics.signature import crack_signature_projection  # noqa: E402
from diagnostics.synchronous import angle_resample, decompose, synchronous_average  # noqa: E402
from schemas.geometry import PAPER_POINTS_PER_REVOLUTION, PAPER_TEETH, PAPER_WINDOW  # noqa: E402

WINDOW, REV, TEETH = PAPER_WINDOW, PAPER_POINTS_PER_REVOLUTION, PAPER_TEETH


def _signal(windows: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    phi = np.arange(REV) / REV
    revolution = np.cos(2 * np.pi * 14 * phi) + 0.4 * np.cos(2 * np.pi * 28 * phi + 0.7)
    x = np.tile(revolution, 2 * windows) + 0.3 * np.random.default_rng(seed).standard_normal(windows * WINDOW)
    return x, np.arange(0, len(x), REV, dtype=np.int64)


def _time(fn, windows: int) -> float:
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) / windows


def _std_numpy(windows):
    def run(x, _pulses):
        for w in x.reshape(windows, WINDOW):
            np.std(w, ddof=1)

    return run


def _std_feature(windows):
    def run(x, _pulses):
        std = FEATURES["std"]
        for w in x.reshape(windows, WINDOW):
            std(w)

    return run


def _charts_direct(windows):
    """The same work as the monitor's STD path, written out by hand: the floor for it."""

    def run(x, _pulses):
        std = FEATURES["std"]
        charts = [ShewhartChart(1.0, 0.01), EwmaChart(1.0, 0.01), CusumChart(1.0, 0.01)]
        for w in x.reshape(windows, WINDOW):
            s = std(w)
            for c in charts:
                c.update(s)

    return run


def _monitor(config, baseline, reference=None):
    def run(x, pulses):
        ConditionMonitor(config, baseline, reference).push(0, x, pulses)

    return run


def _indicators(windows):
    """Every gear indicator and both per-tooth projections, called directly per window."""

    def run(x, pulses):
        reference = np.cos(2 * np.pi * 14 * np.arange(REV) / REV)
        signature = np.exp(-np.arange(REV) / 50.0)
        for k in range(windows):
            start = k * WINDOW
            inside = pulses[(pulses >= start - 2 * REV) & (pulses < start + WINDOW)]
            revolutions = angle_resample(x[start : start + WINDOW], start, inside, REV)
            signals = decompose(synchronous_average(revolutions), TEETH)
            for f in GEAR_INDICATORS.values():
                f(signals)
            tooth_sector_projection(signals.tsa, reference, TEETH)
            crack_signature_projection(signals.tsa, reference, signature, TEETH)

    return run


def _fft_only(windows):
    def run(x, _pulses):
        for w in x.reshape(windows, WINDOW):
            np.fft.rfft(w)

    return run


def sensitivity(seeds: int = 3) -> None:
    """Phase II mean shift of each feature, in phase I sigmas, on the simulated gearbox.

    30 healthy windows (phase I) then 30 with the crack, noise variance 0.001, per crack level and
    seed; the crack_signature signature is the noise-free TSA change per unit crack (from 1 %).
    """
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters

    def clean_tsa(crack):
        gb = Gearbox(GearParameters(), crack=0.0, noise_var=0.001, seed=0, dof="y1")
        gb.generate(WINDOW * 4)
        gb.crack = crack
        block = gb.generate(WINDOW * 4)
        return synchronous_average(angle_resample(block.clean, block.start_index, block.tach_indices, REV))

    signature = (clean_tsa(0.01) - clean_tsa(0.0)) / 0.01
    shown = ["std", "kurtosis", "fm0", "fm4", "na4", "energy_ratio", "sideband_energy_ratio"]
    config = MonitorConfig(
        features=[*shown, "tooth_residual", "crack_signature"], charts=[{"chart": "ewma"}], signature=signature.tolist()
    )
    print(f"median over {seeds} seeds of the phase II mean shift, in phase I sigmas (30 + 30 windows):")
    print(f"{'crack':>6} " + " ".join(f"{n:>10.10}" for n in shown) + f" {'tooth_res.00':>12} {'crack_sig.00':>12}")
    for crack in (0.01, 0.05, 0.10):
        shifts = []
        for seed in range(seeds):
            gb = Gearbox(GearParameters(), crack=0.0, noise_var=0.001, seed=seed + 1, dof="y1")
            monitor = ConditionMonitor(config)
            block = gb.generate(WINDOW * 30)
            monitor.push(block.start_index, block.signal, block.tach_indices)
            gb.crack = crack
            block = gb.generate(WINDOW * 30)
            events = monitor.push(block.start_index, block.signal, block.tach_indices)
            values = [e.values for e in events if type(e).__name__ == "FeatureEvent"]
            names = [*shown, "tooth_residual.00", "crack_signature.00"]
            b = monitor.baseline
            shifts.append([(np.mean([v[n] for v in values]) - b[n].mu0) / b[n].sigma for n in names])
        median = np.median(np.array(shifts), axis=0)
        print(f"{crack:>6.2f} " + " ".join(f"{v:>10.2f}" for v in median[:-2]) + f" {median[-2]:>12.2f} {median[-1]:>12.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--windows", type=int, default=200)
    parser.add_argument("--sensitivity", action="store_true", help="feature shifts on the simulated gearbox")
    args = parser.parse_args()
    if args.sensitivity:
        sensitivity()
        return
    n = args.windows
    x, pulses = _signal(n)

    # Phase II as in service: baselines designed by a monitor from 30 windows of the same process.
    all_features = [*FEATURES, *GEAR_INDICATORS, "tooth_residual", "crack_signature"]
    signature = np.exp(-np.arange(REV) / 50.0) * np.sin(2 * np.pi * np.arange(REV) / 25.0)
    full_config = MonitorConfig(features=all_features, signature=signature.tolist())
    learner = ConditionMonitor(full_config)
    healthy, healthy_pulses = _signal(30, seed=1)
    learner.push(0, healthy, healthy_pulses)
    full_baseline, reference = learner.baseline, learner.reference_tsa
    names = full_config.feature_names
    assert set(tooth_feature_names("crack_signature", TEETH)) <= set(full_baseline.features)
    std_config = MonitorConfig(features=["std"])
    std_baseline = Baseline(features={"std": full_baseline["std"]})
    unchecked = MonitorConfig(features=["std"], sensor=SensorCheck(enabled=False))

    pairs = [
        ("std feature", _std_feature(n), "np.std(ddof=1)", _std_numpy(n)),
        ("monitor: std + 3 charts", _monitor(std_config, std_baseline), "std + 3 charts by hand", _charts_direct(n)),
        ("monitor: std + 3 charts", _monitor(std_config, std_baseline), "the same, no sensor checks",
         _monitor(unchecked, std_baseline)),
        ("full indicator set", _indicators(n), "rfft of the window", _fft_only(n)),
        (
            f"monitor: {len(names)} features x 3 charts",
            _monitor(full_config, full_baseline, reference),
            "full indicator set",
            _indicators(n),
        ),
    ]
    print(f"{n} windows of {WINDOW} samples, {args.repeats} repeats, interleaved; per window:")
    print(f"{'case':<36} {'median':>10} {'spread (min..max)':>22}   {'baseline':<24} {'median':>10}   ratio")
    for name, case, base_name, base in pairs:
        times, base_times = [], []
        for _ in range(args.repeats):
            times.append(_time(lambda: case(x, pulses), n))
            base_times.append(_time(lambda: base(x, pulses), n))
        m, b = statistics.median(times), statistics.median(base_times)
        spread = f"{min(times) * 1e6:.1f}..{max(times) * 1e6:.1f} us"
        print(
            f"{name:<36} {m * 1e6:>8.1f}us {spread:>22}   {base_name:<24} {b * 1e6:>8.1f}us   {m / b:5.2f}"
        )


if __name__ == "__main__":
    main()
