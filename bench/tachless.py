"""Per-window cost of the derived tach (diagnostics.tachless), beside the STD feature and beside the
synchronous monitor it feeds.

Run: .venv/bin/python bench/tachless.py [--repeats 15] [--windows 200]

The signal is the simulated gearbox at the paper's rig (22 Hz, 30.8 kHz, noise variance 0.001), fed
in the simulator's 308-sample chunks; times are per window of 2 800 samples (two revolutions). Each
case is timed ``repeats`` times, interleaved with the others in the same run; the report gives the
median time per window and the spread (min..max over the repeats). Cases:

- std: the STD feature of each window (the yardstick of docs/benchmarks.md `## features`);
- tracker (strongest harmonic) and tracker (first harmonic): TachlessTracker.push of the chunks;
- monitor fm4, channel tach: a ConditionMonitor computing FM4 and NA4 from the simulator's tach;
- monitor fm4, derived tach: the same monitor deriving its tach (tach "derived"), tracker included.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

from diagnostics.features import FEATURES  # noqa: E402
from diagnostics.monitor import ConditionMonitor, MonitorConfig  # noqa: E402
from diagnostics.tachless import TachlessTracker  # noqa: E402
from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ, PAPER_TEETH, PAPER_WINDOW  # noqa: E402

WINDOW, CHUNK, FS = PAPER_WINDOW, 308, PAPER_SAMPLE_RATE


def signal(windows: int):
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters

    block = Gearbox(GearParameters(), noise_var=0.001, seed=0).generate(windows * WINDOW)
    return block.signal, block.tach_indices


def case_std(x, _tach):
    std = FEATURES["std"]
    for w in x.reshape(-1, WINDOW):
        std(w)


def case_tracker(harmonic):
    def run(x, _tach):
        tracker = TachlessTracker(FS, PAPER_TEETH, PAPER_SHAFT_HZ, harmonic=harmonic)
        for start in range(0, x.size, CHUNK):
            tracker.push(start, x[start : start + CHUNK])

    return run


def case_monitor(tach_mode):
    config = MonitorConfig(features=["fm4", "na4"], learn_windows=1_000_000, tach=tach_mode)

    def run(x, tach):
        monitor = ConditionMonitor(config)
        for start in range(0, x.size, CHUNK):
            pulses = tach[(tach >= start) & (tach < start + CHUNK)] if tach_mode == "channel" else None
            monitor.push(start, x[start : start + CHUNK], pulses)

    return run


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=15)
    parser.add_argument("--windows", type=int, default=200)
    args = parser.parse_args(argv)
    x, tach = signal(args.windows)
    cases = {
        "std": case_std,
        "tracker (strongest harmonic)": case_tracker(None),
        "tracker (first harmonic)": case_tracker(1),
        "monitor fm4+na4, channel tach": case_monitor("channel"),
        "monitor fm4+na4, derived tach": case_monitor("derived"),
    }
    times = {name: [] for name in cases}
    for _ in range(args.repeats):
        for name, run in cases.items():
            start = time.perf_counter()
            run(x, tach)
            times[name].append((time.perf_counter() - start) / args.windows * 1e6)
    load = os.getloadavg()[0]
    print(f"us per window of {WINDOW} samples, median (min-max) over {args.repeats} repeats of {args.windows} "
          f"windows; load average {load:.1f}")
    std = statistics.median(times["std"])
    for name, t in times.items():
        m = statistics.median(t)
        print(f"  {name:32} {m:9.1f} ({min(t):.1f}-{max(t):.1f})  x{m / std:.0f} the STD; "
              f"{WINDOW / FS * 1e6 / m:.0f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
