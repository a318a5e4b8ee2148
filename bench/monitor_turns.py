"""The monitor node's loop turns at G gearboxes in lock-step, with and without a state dir.

One real MonitorNode on a real (unconnected) Zenoh session, fed one 10 ms chunk of every gearbox
per loop turn exactly as its inbox would, after phase I on noise whose level steps up 6 % for 3
windows and back (every step raises and clears charts, and every transition saves the gearbox's
state, as in bench/stream.py's latency runs). The figure is the wall time of a turn (take, the
transitions' saves, housekeeping, the features and chart points sent): its mean must stay under
the 10 ms a turn's chunks span, else the node falls behind real time; the longest turns are those
in which every gearbox's window completes.

    .venv/bin/python bench/monitor_turns.py                       # 100 gearboxes, state dir in /tmp and none
    .venv/bin/python bench/monitor_turns.py --gearboxes 10 --runs 5 --dir /dev/shm
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def measure(gearboxes: int, state_dir: Path | None, windows: int = 70, learn: int = 30) -> dict:
    import numpy as np
    import zenoh

    from schemas import accel_chunk, keys
    from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_WINDOW
    from services.nodes.monitor import MonitorNode
    from services.settings import MonitorNodeConfig

    config = MonitorNodeConfig(learn=learn, state_dir=state_dir)
    zc = zenoh.Config()
    zc.insert_json5("scouting/multicast/enabled", "false")
    zc.insert_json5("listen/endpoints", "[]")
    rng = np.random.default_rng(0)
    CHUNK = round(PAPER_SAMPLE_RATE * 0.010)  # 10 ms chunks, 308 samples
    steps = windows * PAPER_WINDOW // CHUNK
    start = (learn + 5) * PAPER_WINDOW // CHUNK

    def chunk(step: int) -> bytes:
        window = step * CHUNK // PAPER_WINDOW
        gain = 1.06 if window >= learn and (window // 3) % 2 == 1 else 1.0
        samples = rng.normal(0.0, 0.078 * gain, CHUNK).astype(np.float32)
        return accel_chunk.encode(step * CHUNK, PAPER_SAMPLE_RATE, step * CHUNK / PAPER_SAMPLE_RATE, samples)

    batches = [[(keys.accel(f"g{i}"), chunk(step)) for i in range(gearboxes)] for step in range(steps)]
    turns = []
    with zenoh.open(zc) as session:
        node = MonitorNode(config, session, "bench")
        for step, batch in enumerate(batches):
            t0 = time.perf_counter()
            now = time.monotonic()
            node.take(batch, now)
            node.save_transitions()
            node.report_saves()
            node.housekeeping(now)
            node.send()
            if step >= start:
                turns.append(time.perf_counter() - t0)
        node.close_state_dir()
        alarms = sum(s.counters["alarms"] for s in node.streams.values())
    turns.sort()
    return {"mean_ms": 1e3 * statistics.fmean(turns), "p50_ms": 1e3 * turns[len(turns) // 2],
            "p99_ms": 1e3 * turns[int(0.99 * (len(turns) - 1))], "max_ms": 1e3 * turns[-1], "alarms": alarms}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--gearboxes", type=int, default=100)
    p.add_argument("--runs", type=int, default=3, help="runs of each setup, interleaved (default 3)")
    p.add_argument("--dir", type=Path, default=None, help="where the state dirs are made (default: the temp dir)")
    p.add_argument("--one", choices=["dir", "none"], default=None, help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.one is not None:
        import json

        with tempfile.TemporaryDirectory(dir=args.dir) as d:
            result = measure(args.gearboxes, Path(d) if args.one == "dir" else None)
        print(json.dumps(result))
        return 0
    import json
    import os

    results: dict[str, list[dict]] = {"dir": [], "none": []}
    for run in range(args.runs):
        for setup in results:
            argv = [sys.executable, __file__, "--one", setup, "--gearboxes", str(args.gearboxes)]
            if args.dir is not None:
                argv += ["--dir", str(args.dir)]
            out = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
            results[setup].append(json.loads(out.strip().splitlines()[-1]))
            print(f"run {run + 1} {setup:>4} (load {os.getloadavg()[0]:.1f}): {results[setup][-1]}", file=sys.stderr)
    for setup, rows in results.items():
        print(f"{args.gearboxes} gearboxes, state dir {setup}: " + ", ".join(
            f"{k} {statistics.median(r[k] for r in rows):.2f} ({min(r[k] for r in rows):.2f}-{max(r[k] for r in rows):.2f})"
            for k in ("mean_ms", "p50_ms", "p99_ms", "max_ms")) + f", n={len(rows)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
