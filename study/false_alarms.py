"""False alarms per hour on healthy data, through the ConditionMonitor itself.

At constant speed every healthy window's clean part is the same (study.cases checks it), so a long
healthy stream is the model's clean steady-state response repeated, plus fresh Gaussian noise per
sample (Eq 8), with the tach pulse of every revolution. Each run is one monitor: its own phase I on
the first `learn_windows` windows of its stream, then an hour (or `hours`) of monitoring; the count is
of alarms *raised* (a chart going out of control; staying out is one alarm).
"""

from __future__ import annotations

import numpy as np

from schemas.geometry import PAPER_SAMPLE_RATE
from study.cases import noise_rng
from study.paper import WINDOW_SIZE

CHUNK_WINDOWS = 110  # 10 s of signal per push


def healthy_stream(config, seed: int, run: int, windows: int):
    """(first_index, samples, tach) chunks of a healthy stream of `windows` windows."""
    from study.cases import simulate_case

    case = simulate_case("healthy", 0.0, 2)
    rev = int(round(case.fs / case.shaft_hz))
    clean = np.tile(case.windows(1)[0], CHUNK_WINDOWS)
    phase = int(case.tach_indices[0] % rev)
    rng = noise_rng(seed, "false_alarms", f"learn_{config.learn_windows}", run)
    n = CHUNK_WINDOWS * WINDOW_SIZE
    for start in range(0, windows * WINDOW_SIZE, n):
        x = clean + np.sqrt(0.001) * rng.standard_normal(n)
        tach = np.arange(start + phase, start + n, rev, dtype=np.int64) if config.synchronous else None
        yield start, x, tach


def alarms_per_hour(config, seed: int, runs: int, hours: float = 1.0) -> dict:
    """Raised alarms per hour of monitoring, per run (each run its own phase I and noise)."""
    from diagnostics.monitor import AlarmEvent, ConditionMonitor

    fs = PAPER_SAMPLE_RATE
    per_hour = round(hours * 3600 * fs / WINDOW_SIZE)
    windows = config.learn_windows + per_hour
    counts = []
    for r in range(runs):
        monitor = ConditionMonitor(config)
        raised = 0
        for start, x, tach in healthy_stream(config, seed, r, windows):
            raised += sum(1 for e in monitor.push(start, x, tach)
                          if isinstance(e, AlarmEvent) and e.transition == "raised")
        counts.append(raised / hours)
    c = np.array(counts)
    return {"runs": runs, "hours_per_run": hours, "learn_windows": config.learn_windows,
            "windows_per_hour": per_hour, "alarms_per_hour": counts,
            "median": float(np.median(c)), "mean": float(c.mean()),
            "q05": float(np.quantile(c, 0.05)), "q95": float(np.quantile(c, 0.95))}


def main(argv: list[str] | None = None) -> int:
    """python -m study.false_alarms [--runs N] [--hours H] [--learn N ...] [--detector FILE]"""
    import argparse
    import json

    from diagnostics.monitor import MonitorConfig

    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--hours", type=float, default=0.25, help="monitored hours per run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--learn", type=int, nargs="+", default=[30, 300], help="phase I lengths of the default monitor")
    parser.add_argument("--detector", default=None, help="also a detector preset (its own phase I)")
    args = parser.parse_args(argv)
    configs = {f"default, learn {n}": MonitorConfig(learn_windows=n) for n in args.learn}
    if args.detector:
        from schemas.detector import load_detector

        preset = load_detector(args.detector)
        configs[f"{preset.name}, learn {preset.learn_windows}"] = preset.monitor_config()
    for name, config in configs.items():
        r = alarms_per_hour(config, args.seed, args.runs, args.hours)
        print(json.dumps({"monitor": name, **{k: v for k, v in r.items() if k != "alarms_per_hour"},
                          "alarms_per_hour": [round(v, 2) for v in r["alarms_per_hour"]]}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
