"""Reproduce the paper end to end on the model and write a report a reliability engineer can read.

Writes DIR/report.md, DIR/report.html (PNG figures in DIR/figures/), DIR/results.json and the
detector presets DIR/detector-crack-signature.json and DIR/detector-fm4-cusum.json (for
`gearmon monitor --detector FILE`). The report holds the paper's Fig 5-15, Table 3 (SNR) and Table 4 side by side with the paper's numbers, the same design
and test repeated over N independent noise seeds (probability of a signal, out-of-control counts,
detection delay, false alarms, Monte Carlo beside computed ARL, effect sizes), every feature under
every chart at equal in-control ARL (370 and 10 000 windows), and a speed run-up. The same seed gives
the same report.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

# The study is one thread of numpy work; BLAS threads spinning on a shared 2-core machine only
# slow its small matrix solves (the ARL integral equations). Set before numpy is imported.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from services.errors import UsageError, make_directory
from services.logs import progress_enabled


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, type=Path, metavar="DIR",
                        help="directory for report.md, report.html, results.json and figures/ (created)")
    parser.add_argument("--runs", type=int, default=None, metavar="N",
                        help="Monte Carlo runs of the paper's design and test (default 1000; 50 with --quick)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="seed of every noise realisation (default 0); the same seed gives the same report")
    parser.add_argument("--quick", action="store_true",
                        help="CI sizes: 50 runs, shorter comparisons and run-up (under a minute)")
    parser.add_argument("--no-progress", action="store_true",
                        help="no progress bar on stderr (there is none when stderr is not a terminal)")


def run(args: argparse.Namespace) -> int:
    from study.pipeline import StudyConfig, main

    if args.runs is not None and args.runs < (50 if args.quick else 2):
        raise UsageError(f"--runs must be at least {50 if args.quick else 2}, got {args.runs}")
    if args.seed < 0:
        raise UsageError(f"--seed must be >= 0, got {args.seed}")
    out = args.out
    make_directory(out, "--out")
    if args.quick:
        config = StudyConfig.quick_sizes(out, seed=args.seed, runs=args.runs, progress=not args.no_progress and progress_enabled())
    else:
        config = StudyConfig(out=out, seed=args.seed, runs=args.runs or 1000, progress=not args.no_progress and progress_enabled())
    results = main(config)
    best = results["best_detector"].get("10000")
    print(f"report: {out / 'report.md'}  {out / 'report.html'}  {out / 'results.json'}")
    for name in results.get("detector_files", []):
        print(f"detector preset: {out / name} (gearmon monitor --detector {out / name})")
    if best:
        print(f"best detector at ARL0 10 000: {best['key']} detects {best['smallest_crack']} "
              f"with median delay {best['median_delay_s']:.3g} s")
    return 0
