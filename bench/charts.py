"""Cost of the control charts per window and of one ARL, each beside its baseline.

Run: .venv/bin/python bench/charts.py [--repeats 15] [--windows 2000]

Charts: ``windows`` windows of 2 800 samples; per window the STD (numpy, ddof=1) and one update of
each of Shewhart, EWMA (exact limits) and CUSUM, against the STD alone (the floor) and against the
three recursions written inline as bare float arithmetic (what the classes add). ARL: one
evaluation of each method against a Monte Carlo estimate with the chart classes (the usual
alternative), reported with its relative standard error. Cases and baselines are interleaved in
one run; the report gives medians over the repeats, the spread (min..max) and the ratio.
Targets (issue 3): STD + 3 charts <= 50 us per window (>= 20 000 windows/s); one ARL <= 50 ms.
BLAS runs on one thread (set before numpy loads): the targets are for one core, and on a loaded
machine idle BLAS threads spinning make small matrix products slow and erratic.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from diagnostics.arl import cusum_arl, ewma_arl, monte_carlo_arl, shewhart_arl  # noqa: E402
from diagnostics.charts import CusumChart, EwmaChart, ShewhartChart  # noqa: E402
from schemas.geometry import PAPER_WINDOW  # noqa: E402

WINDOW = PAPER_WINDOW


def _std_only(windows: np.ndarray):
    def run():
        for w in windows:
            float(np.std(w, ddof=1))

    return run


def _std_and_charts(windows: np.ndarray, mu0: float, sigma: float):
    def run():
        charts = [ShewhartChart(mu0, sigma, K=3.0), EwmaChart(mu0, sigma, lam=0.2, L=3.0),
                  CusumChart(mu0, sigma, k=0.5, h=5.0)]
        for w in windows:
            s = float(np.std(w, ddof=1))
            for c in charts:
                c.update(s)

    return run


def _std_and_inline(windows: np.ndarray, mu0: float, sigma: float):
    """The three recursions as bare floats: no objects, no points, no validation."""

    def run():
        z, cp, cm, i = mu0, 0.0, 0.0, 0
        lam, K, H, q = 0.2, 0.5 * sigma, 5.0 * sigma, 0.2 / 1.8
        signals = 0
        for w in windows:
            s = float(np.std(w, ddof=1))
            i += 1
            signals += abs(s - mu0) > 3.0 * sigma
            z = lam * s + (1 - lam) * z
            signals += abs(z - mu0) > 3.0 * sigma * math.sqrt(q * (1 - (1 - lam) ** (2 * i)))
            cp = max(0.0, cp + s - mu0 - K)
            cm = max(0.0, cm + mu0 - K - s)
            signals += cp > H or cm > H

    return run


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _report(name: str, base_name: str, times: list[float], base: list[float], unit: float, label: str) -> None:
    m, b = statistics.median(times), statistics.median(base)
    spread = f"{min(times) / unit:.2f}..{max(times) / unit:.2f}"
    print(f"{name:<34} {m / unit:>9.2f} {label} ({spread})   {base_name:<30} {b / unit:>9.2f} {label}   ratio {m / b:5.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--windows", type=int, default=2000)
    parser.add_argument("--mc-runs", type=int, default=200, help="Monte Carlo runs of the ARL baseline")
    args = parser.parse_args()

    rng = np.random.default_rng(0)
    windows = 0.08 * rng.standard_normal((args.windows, WINDOW))
    mu0, sigma = 0.08, 0.0011
    print(f"charts: {args.windows} windows of {WINDOW} samples, {args.repeats} repeats, interleaved; per window")
    cases = [
        ("STD + Shewhart + EWMA + CUSUM", _std_and_charts(windows, mu0, sigma)),
        ("STD alone (np.std ddof=1)", _std_only(windows)),
        ("STD + 3 recursions inline", _std_and_inline(windows, mu0, sigma)),
    ]
    times = {name: [] for name, _ in cases}
    for _ in range(args.repeats):
        for name, fn in cases:
            times[name].append(_timed(fn) / args.windows)
    main_name = cases[0][0]
    for base_name, _ in cases[1:]:
        _report(main_name, base_name, times[main_name], times[base_name], 1e-6, "us")
    m = statistics.median(times[main_name])
    charts_only = m - statistics.median(times[cases[1][0]])
    print(f"  -> {1 / m:,.0f} windows/s; the three chart updates alone: {charts_only * 1e6:.2f} us per window")

    print(f"\nARL: one evaluation, {args.repeats} repeats; baseline Monte Carlo with {args.mc_runs} runs")
    arl_cases = [
        ("Shewhart K=3 (closed form)", lambda: shewhart_arl(0.0, K=3.0),
         lambda: ShewhartChart(0.0, 1.0, K=3.0)),
        ("EWMA 0.2/3 asymptotic", lambda: ewma_arl(0.2, 3.0, limits="asymptotic"),
         lambda: EwmaChart(0.0, 1.0, lam=0.2, L=3.0, limits="asymptotic")),
        ("EWMA 0.2/3 exact", lambda: ewma_arl(0.2, 3.0, limits="exact"),
         lambda: EwmaChart(0.0, 1.0, lam=0.2, L=3.0)),
        ("EWMA 0.1/2.7 exact", lambda: ewma_arl(0.1, 2.7, limits="exact"),
         lambda: EwmaChart(0.0, 1.0, lam=0.1, L=2.7)),
        ("EWMA 0.05/2.615 exact", lambda: ewma_arl(0.05, 2.615, limits="exact"),
         lambda: EwmaChart(0.0, 1.0, lam=0.05, L=2.615)),
        ("CUSUM k=0.5 h=5 two-sided", lambda: cusum_arl(0.5, 5.0),
         lambda: CusumChart(0.0, 1.0, k=0.5, h=5.0)),
    ]
    for name, numerical, make in arl_cases:
        t_num = [_timed(numerical) for _ in range(args.repeats)]
        value = numerical()
        t_mc = []
        for r in range(3):  # Monte Carlo is slow: three repeats are enough for its median
            t0 = time.perf_counter()
            mc = monte_carlo_arl(make, 0.0, runs=args.mc_runs, seed=r)
            t_mc.append(time.perf_counter() - t0)
        _report(name, f"MC (ARL {mc.arl:.0f} +/- {100 * mc.std_error / mc.arl:.0f} %)", t_num, t_mc, 1e-3, "ms")
        print(f"  -> ARL0 = {value:.2f}")


if __name__ == "__main__":
    main()
