"""The monitor's per-gearbox core in one process, side by side with another checkout's.

What the monitor node does with each accel payload once Zenoh has delivered it, without Zenoh:
decode the binary chunk, check it, window it, STD + Shewhart + EWMA + CUSUM on every window after
phase I, and build and serialise every feature, chart point and alarm message. G gearboxes of
pre-generated noise (the paper's healthy STD), chunk by chunk, round robin as the node's inbox
delivers them. The figure is CPU time (process_time) per chunk after phase I, this checkout and
the --before one (e.g. `git archive <commit> | tar -x -C DIR`) in separate processes, interleaved
run by run so that both see the same load.

    .venv/bin/python bench/monitor_stream.py --before /tmp/gearmon-before
    .venv/bin/python bench/monitor_stream.py --before DIR --chunk 3080 --chunks 60 --runs 5
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def measure(chunk: int, chunks: int, gearboxes: int) -> float:
    """CPU microseconds per chunk through the stream of whatever checkout is on sys.path."""
    import numpy as np

    from diagnostics.monitor import ConditionMonitor
    from schemas import accel_chunk
    from schemas.geometry import PAPER_SAMPLE_RATE

    # The older layout first: a module this checkout lacks must not be found in the installed one.
    try:
        from services.monitor import GearboxStream  # a checkout from before services/monitoring/
    except ImportError:
        from services.monitoring.stream import GearboxStream
    try:
        from services.config import MonitorNodeConfig  # a checkout from before services/settings/
    except ImportError:
        from services.settings import MonitorNodeConfig

    fs = PAPER_SAMPLE_RATE
    config = MonitorNodeConfig(learn=5).monitor_config()
    x = np.random.default_rng(0).normal(0.0, 0.078, chunk * chunks).astype(np.float32)
    payloads = [accel_chunk.encode(i * chunk, fs, i * chunk / fs, x[i * chunk:(i + 1) * chunk]) for i in range(chunks)]
    streams = [GearboxStream(f"gb{i}", ConditionMonitor(config), "bench") for i in range(gearboxes)]

    def feed(lo: int, hi: int) -> float:
        start = time.process_time()
        for payload in payloads[lo:hi]:
            for stream in streams:
                stream.accept_accel(payload)
                if stream.due():
                    for topic, _, message in stream.flush():
                        if topic == "alarm":
                            message.model_dump_json()
                        elif topic != "baseline":
                            message().model_dump_json()
        return time.process_time() - start

    with np.errstate(invalid="ignore"):  # as the node's loop did around a batch before
        warm = chunks // 3  # phase I (5 windows) and the first charts
        feed(0, warm)
        seconds = feed(warm, chunks)
    return seconds / (gearboxes * (chunks - warm)) * 1e6


def run_in(tree: Path, args) -> float:
    env = {**os.environ, "PYTHONSAFEPATH": "1", "PYTHONPATH": str(tree)}
    out = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--measure", "--chunk", str(args.chunk),
         "--chunks", str(args.chunks), "--gearboxes", str(args.gearboxes)],
        env=env, capture_output=True, text=True, check=True,
    )
    return float(out.stdout.strip().splitlines()[-1])


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--before", type=Path, default=None, metavar="DIR", help="the other checkout, run beside this one")
    p.add_argument("--chunk", type=int, default=308, help="samples per chunk (default 308, 10 ms at 30.8 kHz)")
    p.add_argument("--chunks", type=int, default=300, help="chunks per gearbox (default 300)")
    p.add_argument("--gearboxes", type=int, default=50, help="gearboxes (default 50)")
    p.add_argument("--runs", type=int, default=3, help="runs of each checkout, interleaved (default 3)")
    p.add_argument("--json", type=Path, default=None, help="also write the results here")
    p.add_argument("--measure", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.measure:
        print(f"{measure(args.chunk, args.chunks, args.gearboxes):.3f}")
        return 0
    trees = {"now": ROOT, **({"before": args.before.resolve()} if args.before else {})}
    results: dict[str, list[float]] = {name: [] for name in trees}
    load = os.getloadavg()[0]
    for _ in range(args.runs):
        for name, tree in trees.items():
            results[name].append(run_in(tree, args))
    summary = {name: {"median_us": statistics.median(v), "min_us": min(v), "max_us": max(v), "runs": v}
               for name, v in results.items()}
    for name, s in summary.items():
        print(f"{name}: {s['median_us']:.2f} us per chunk ({s['min_us']:.2f}-{s['max_us']:.2f}, n={args.runs})")
    if args.before:
        print(f"now / before: {summary['now']['median_us'] / summary['before']['median_us']:.2f}")
    print(f"load average {load:.1f} -> {os.getloadavg()[0]:.1f}")
    if args.json:
        args.json.write_text(json.dumps({"args": vars(args) | {"before": str(args.before), "json": str(args.json)},
                                         "results": summary}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
