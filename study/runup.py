"""Non-stationary operation (the paper's future work): a speed run-up with a load change.

The pinion runs up from 10 to 22 Hz over `ramp_s` seconds (a raised-cosine ramp) while the load steps from 60 % to 100 % of
the calibrated torque halfway through, then holds at 22 Hz. The monitor (diagnostics.monitor.
ConditionMonitor, the one streaming code path) is designed on healthy data, either at the steady 22 Hz
(as the paper designs) or on one healthy run-up, and then watches the run-up on a healthy gear and on
the 10 % crack, with two features side by side: the plain time-domain STD and the order-tracked FM4 (kurtosis of the difference signal of
the angle-domain TSA, from the tach). Windows are 6 160 samples, two revolutions at the lowest speed, so
every window holds a whole revolution.

The clean run-up is deterministic (the same schedule every run), so each case is simulated once and
every run adds its own noise.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ
from study.cases import noise_rng, read_only
from study.paper import CASES

WINDOW = 6160  # samples: two revolutions at 10 Hz, 4.4 at 22 Hz
LOW_HZ, HIGH_HZ = 10.0, PAPER_SHAFT_HZ
LOAD_BEFORE, LOAD_AFTER = 0.6, 1.0
FEATURES = ("std", "fm4")
CHART_LABELS = {"shewhart": "Shewhart", "ewma": "EWMA"}


def schedules(ramp_s: float, torque: float):
    """Speed (Hz) and motor torque (N m) as functions of time."""

    def speed(t):
        # A smooth step (raised cosine): the speed and its rate are continuous, as in a drive's run-up.
        u = np.clip(np.asarray(t, dtype=float) / ramp_s, 0.0, 1.0)
        return LOW_HZ + (HIGH_HZ - LOW_HZ) * 0.5 * (1.0 - np.cos(np.pi * u))

    def load(t):
        return torque * np.where(np.asarray(t, dtype=float) < ramp_s / 2, LOAD_BEFORE, LOAD_AFTER)

    return speed, load


@functools.lru_cache(maxsize=8)
def simulate(crack: float, seconds: float, ramp_s: float | None):
    """Clean signal and tach of one case: the run-up (ramp_s given) or steady 22 Hz (None).

    Deterministic, so it is simulated once per process (the arrays are read-only)."""
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters

    params = GearParameters()
    if ramp_s is None:
        gb = Gearbox(params, crack=crack)
    else:
        speed, load = schedules(ramp_s, params.motor_torque)
        gb = Gearbox(params, crack=crack, speed=speed, torque=load)
    n = int(seconds * gb.fs) // WINDOW * WINDOW
    block = gb.generate(n)
    return read_only(block.clean), read_only(block.tach_indices, np.int64), gb.fs


def monitor_config(arl0: float):
    from diagnostics import arl
    from diagnostics.charts import EwmaSpec, ShewhartSpec
    from diagnostics.monitor import MonitorConfig

    return MonitorConfig(
        window=WINDOW, features=list(FEATURES), learn_windows=100,
        charts=[ShewhartSpec(K=arl.solve_limit("shewhart", arl0)[1]),
                EwmaSpec(lam=0.2, L=arl.solve_limit("ewma", arl0, lam=0.2, limits="exact")[1], limits="exact")],
    )


def run_monitor(monitor, signal: np.ndarray, tach: np.ndarray, chunk: int = int(PAPER_SAMPLE_RATE)):
    """Push a stream through a monitor in chunks; (feature, chart) -> list of chart points in order."""
    from diagnostics.monitor import BaselineEvent, ChartEvent

    points: dict[tuple[str, str], list] = {}
    baseline = None
    for start in range(0, signal.size, chunk):
        stop = min(start + chunk, signal.size)
        pulses = tach[(tach >= start) & (tach < stop)]
        for e in monitor.push(start, signal[start:stop], pulses):
            if isinstance(e, ChartEvent):
                points.setdefault((e.feature, e.chart), []).append(e.point)
            elif isinstance(e, BaselineEvent):
                baseline = e.baseline
    return points, baseline


DESIGNS = {"steady": "designed at steady 22 Hz", "runup": "designed on a healthy run-up"}


def study(seed: int, runs: int, noise_var: float, quick: bool,
          progress: Callable[[int], None] = lambda n: None, arl0: float = 10000.0) -> dict:
    """Watch `runs` healthy and cracked run-ups per feature, with two phase-I designs side by side:
    on healthy data at steady 22 Hz (the paper's way), and on one healthy run-up of its own noise
    (phase I that has seen the operating range)."""
    from diagnostics.monitor import ConditionMonitor

    ramp_s = 8.0 if quick else 30.0
    hold_s = 2.0 if quick else 5.0
    config = monitor_config(arl0)
    steady_clean, steady_tach, fs = simulate(0.0, config.learn_windows * WINDOW / PAPER_SAMPLE_RATE + 0.01, None)
    clean = {case: simulate(CASES[case], ramp_s + hold_s, ramp_s) for case in ("healthy", "crack3")}
    n_windows = clean["healthy"][0].size // WINDOW
    learn = {"steady": (config, steady_clean, steady_tach),
             "runup": (config.model_copy(update={"learn_windows": n_windows}), *clean["healthy"][:2])}
    window_s = WINDOW / fs
    speed, _ = schedules(ramp_s, 1.0)
    outcome: dict = {}
    panels: dict = {}
    for r in range(runs):
        for design, (cfg, lx, lt) in learn.items():
            learner = ConditionMonitor(cfg)
            noise = np.sqrt(noise_var) * noise_rng(seed, "runup", f"learn_{design}", r).standard_normal(lx.size)
            run_monitor(learner, lx + noise, lt)
            for case, (x, tach, _) in clean.items():
                mon = ConditionMonitor(cfg, baseline=learner.baseline)
                y = x + np.sqrt(noise_var) * noise_rng(seed, "runup", case, r).standard_normal(x.size)
                points, _ = run_monitor(mon, y, tach)
                for (feature, chart), pts in points.items():
                    ooc = np.array([p.out_of_control for p in pts])
                    entry = outcome.setdefault(design, {}).setdefault(feature, {}).setdefault(chart, {}).setdefault(
                        case, {"first_signal": [], "ooc_fraction": []})
                    hits = np.flatnonzero(ooc)
                    entry["first_signal"].append(int(hits[0]) + 1 if hits.size else None)
                    entry["ooc_fraction"].append(float(ooc.mean()))
                    if r == 0 and chart == "ewma":
                        panels.setdefault(design, []).append((f"{feature}, {case}", pts))
        progress(1)
    rows = []
    for design, features in outcome.items():
        for feature, charts in features.items():
            for chart, cases in charts.items():
                for case, e in cases.items():
                    first = [f for f in e["first_signal"] if f is not None]
                    e["p_signal"] = len(first) / runs
                    e["median_first_signal_s"] = float(np.median(first) * window_s) if len(first) * 2 > runs else None
                    e["mean_ooc_fraction"] = float(np.mean(e["ooc_fraction"]))
                    rows.append([DESIGNS[design], feature, CHART_LABELS.get(chart, chart), case, runs,
                                 e["p_signal"], e["median_first_signal_s"], e["mean_ooc_fraction"]])
    speeds = speed((np.arange(n_windows) + 0.5) * window_s)
    expected = 1 - (1 - 1 / arl0) ** n_windows
    summary = (
        f"{runs} runs of a {ramp_s:g} s run-up from {LOW_HZ:g} to {HIGH_HZ:g} Hz (raised cosine) with the load "
        f"stepping from {LOAD_BEFORE:.0%} to {LOAD_AFTER:.0%} at {ramp_s / 2:g} s, then {hold_s:g} s at "
        f"{HIGH_HZ:g} Hz ({n_windows} windows of {WINDOW} samples), through the ConditionMonitor. Charts at "
        f"ARL0 = {arl0:g} windows (a false alarm within the run-up expected in {expected:.1%} of healthy runs), "
        f"designed either on {config.learn_windows} healthy windows at steady {HIGH_HZ:g} Hz or on one healthy "
        "run-up (its own noise). 'P(signal)' on the healthy gear is the probability of a false alarm."
    )
    return {
        "results": {
            "ramp_s": ramp_s, "hold_s": hold_s, "window_samples": WINDOW, "window_seconds": window_s,
            "arl0": arl0, "runs": runs, "windows": n_windows, "speed_hz": speeds.tolist(),
            "expected_false_alarm_probability": expected,
            "monitor_config": config.model_dump(mode="json"), "outcome": outcome, "summary": summary,
            "table": {"headers": ["design", "feature", "chart", "case", "runs", "P(signal)",
                                  "median first signal (s)", "out-of-control fraction"], "rows": rows},
        },
        "panels": {design: {"title": f"Run-up, EWMA charts, {DESIGNS[design]} (run 0)", "panels": p}
                   for design, p in panels.items()},
    }
