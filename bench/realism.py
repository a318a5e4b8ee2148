"""Cost of the simulator's realism options: 2.727 s of signal (84 000 samples) through Gearbox, each
option beside the paper's stream, and the periodic fast path with the measurement chain.

Run: .venv/bin/python bench/realism.py [--repeats 5]

Times are CPU seconds of this process (one thread), medians over the repeats with the spread
(min..max), after the start-up (construction is timed apart: it integrates the 5 s start-up).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

from gearmodel.gearbox import Gearbox  # noqa: E402
from gearmodel.measurement import MeasurementChain  # noqa: E402
from gearmodel.simulation import simulate  # noqa: E402

N = 84000
CASES = {
    "paper (step crack, white noise)": {},
    "smooth crack": {"crack_profile": "smooth"},
    "speed fluctuation 0.5 % at 1 Hz": {"speed_fluctuation": 0.005},
    "tach offset 3.5 + jitter 0.5 samples": {"chain": MeasurementChain(tach_offset=3.5, tach_jitter=0.5)},
    "pink noise": {"chain": MeasurementChain(noise_colour="pink")},
    "band noise": {"chain": MeasurementChain(noise_colour="band")},
    "anti-alias 10 kHz, order 4, oversample 4": {"chain": MeasurementChain(antialias_hz=10000.0)},
    "anti-alias 10 kHz, order 4, oversample 2": {"chain": MeasurementChain(antialias_hz=10000.0, oversample=2)},
}


def cpu(fn):
    t0 = time.process_time()
    out = fn()
    return time.process_time() - t0, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    Gearbox(crack=0.05).generate(10)  # compile once
    print(f"| case | construct (s) | 2.727 s of signal (s) | x real time |\n|---|---|---|---|")
    for name, kw in CASES.items():
        build, run = [], []
        for _ in range(args.repeats):
            b, gb = cpu(lambda: Gearbox(crack=0.05, noise_var=0.001, **kw))
            r, _ = cpu(lambda: gb.generate(N))
            build.append(b)
            run.append(r)
        med = statistics.median(run)
        print(f"| {name} | {statistics.median(build):.3f} | {med:.3f} ({min(run):.3f}..{max(run):.3f}) | "
              f"{N / 30800 / med:.0f} |")
    for name, kw in (("periodic, paper", {}), ("periodic, anti-alias 10 kHz + smooth crack",
                                                {"chain": MeasurementChain(antialias_hz=10000.0), "crack_profile": "smooth"})):
        times = [cpu(lambda: simulate(crack=0.05, duration=N / 30800, noise_var=0.001, method="periodic", **kw))[0]
                 for _ in range(args.repeats)]
        print(f"| {name} (solve + 84 000 noisy samples) | - | {statistics.median(times):.3f} "
              f"({min(times):.3f}..{max(times):.3f}) | {N / 30800 / statistics.median(times):.0f} |")


if __name__ == "__main__":
    main()
