"""Scale-out of the monitor group on this machine: one plain `gearmon monitor` beside groups of 1, 2
and 3 members (`--group bench`) in the same run, interleaved run by run so that all see the same load.

1. throughput: S gearboxes' pre-generated chunks published as fast as blocking congestion control
   lets them through one router (zero loss by construction: every window must come out, and the
   statuses' gaps / rejected / missed samples must stay 0). Capacity in 30.8 kHz streams = windows
   per second x 2800 / 30800. Every member receives every gearbox's chunks (it must see them to
   discover the gearboxes and to keep its standby copies) and windows only its share.
2. latency: N streams at 1x whose noise level toggles every few windows; alarm at a subscriber minus
   publication of the chunk holding the window's last sample (bench/stream.py's measure).

    .venv/bin/python bench/group.py                    # 3 throughput and 2 latency runs per setup (~15 min)
    .venv/bin/python bench/group.py --quick            # 1 run each, shorter
    .venv/bin/python bench/group.py --members 0 1      # the plain monitor and a group of 1 only

Pre-generated noise stands in for the simulator, as in bench/stream.py. Every setup's source, the
plain monitor's too, pauses GROUP_PRIME_S after the first chunk of every gearbox (a group's members
share the gearboxes out meanwhile), so that all start the same way.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from stream import CHUNK, FS, GROUP_PRIME_S, WINDOW, spread, trial_latency, trial_monitor  # noqa: E402


def name(members: int) -> str:
    return "plain" if members == 0 else f"group of {members}"


def percentiles(values: list[float]) -> dict:
    lat = np.array(values) * 1e3
    if not lat.size:
        return {"n": 0}
    return {"n": int(lat.size), "p50_ms": float(np.percentile(lat, 50)), "p99_ms": float(np.percentile(lat, 99)),
            "max_ms": float(lat.max())}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--members", type=int, nargs="+", default=[0, 1, 2, 3],
                   help="setups: 0 is one plain monitor, N a group of N members (default 0 1 2 3)")
    p.add_argument("--streams", type=int, default=200, help="gearboxes in the throughput runs (default 200)")
    p.add_argument("--chunks", type=int, default=300, help="chunks of 308 samples per gearbox per throughput run")
    p.add_argument("--repeats", type=int, default=3, help="throughput runs per setup (default 3)")
    p.add_argument("--latency-streams", type=int, default=100, help="streams in the latency runs (default 100)")
    p.add_argument("--latency-seconds", type=float, default=12.0, help="sensor seconds per latency run")
    p.add_argument("--latency-repeats", type=int, default=2, help="latency runs per setup (default 2)")
    p.add_argument("--quick", action="store_true", help="1 run each, shorter")
    p.add_argument("--json", type=Path, default=None, help="also write the raw results here")
    args = p.parse_args(argv)
    if args.quick:
        args.repeats, args.chunks, args.latency_repeats, args.latency_seconds = 1, 150, 1, 8.0
    results: dict = {"load_average_start": os.getloadavg()[0], "streams": args.streams, "chunks": args.chunks,
                     "throughput": {name(m): [] for m in args.members},
                     "latency": {name(m): [] for m in args.members}}
    for r in range(args.repeats):
        line = f"throughput run {r + 1} ({args.streams} gearboxes x {args.chunks} chunks):"
        for m in args.members:
            rate, per_cpu, loss, threads = trial_monitor(args.streams, args.chunks, CHUNK, group=m, prime=GROUP_PRIME_S)
            row = {"streams": rate * WINDOW / FS, "per_cpu_s": per_cpu * CHUNK / FS, "loss": loss,
                   "us_per_chunk": sum(threads.values()), "load": os.getloadavg()[0]}
            results["throughput"][name(m)].append(row)
            line += (f" {name(m)} {row['streams']:.0f} streams ({row['us_per_chunk']:.1f} us CPU per chunk, "
                     f"loss {loss});")
        print(line, flush=True)
    for r in range(args.latency_repeats):
        line = f"latency run {r + 1} ({args.latency_streams} streams at 1x):"
        for m in args.members:
            lat = percentiles(trial_latency(args.latency_streams, args.latency_seconds, group=m, prime=GROUP_PRIME_S))
            results["latency"][name(m)].append({**lat, "load": os.getloadavg()[0]})
            line += (f" {name(m)} {lat['n']} alarms p50 {lat.get('p50_ms', float('nan')):.1f} ms "
                     f"p99 {lat.get('p99_ms', float('nan')):.1f} ms;")
        print(line, flush=True)
    print("summary (median [min-max] over the runs):")
    for m in args.members:
        t, lat = results["throughput"][name(m)], [x for x in results["latency"][name(m)] if x["n"]]
        line = f"  {name(m)}:"
        if t:
            line += (f" {spread([x['streams'] for x in t])} streams at zero loss (losses {[x['loss'] for x in t]}), "
                     f"{spread([x['us_per_chunk'] for x in t])} us CPU per chunk (all members);")
        if lat:
            line += (f" alarm latency p50 {spread([x['p50_ms'] for x in lat])} ms, "
                     f"p99 {spread([x['p99_ms'] for x in lat])} ms")
        print(line)
    results["load_average_end"] = os.getloadavg()[0]
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
