"""Soak: the whole chain for a long time, memory and queues watched.

    .venv/bin/python bench/soak.py                       # 10 minutes, 10x real time, 3 gearboxes
    .venv/bin/python bench/soak.py --duration 40 --json soak.json

Runs a router, one monitor for every gearbox, a recorder (rotating files, the finished ones deleted
as it goes so the disk stays bounded) and one simulator per gearbox (the first develops a 10 % crack
half way), all as `gearmon` subprocesses on 127.0.0.1. Every --period seconds it samples:

- the resident memory (VmRSS from /proc/<pid>/status) of every process;
- per gearbox, how far the monitor is behind its simulator, in samples, from their status messages
  (sim last_index minus monitor last_index): every queue between them — zenoh's, the monitor's
  inbox — holds at most that much, so a lag that does not grow means no queue grows;
- the simulators' late chunks (sent after their due time: the chain could not keep the pace);
- the CPU time of every process (utime + stime from /proc/<pid>/stat), and of each of its threads
  by name, so that what limits the speed shows: a process near one core (its main thread near
  100 %) is the one the chain waits for.

Memory is called flat when, after the warm-up (--warmup, the first half by default), the
least-squares slope of RSS is under --flat-mb-per-min for every process. (The monitor's RSS climbs
for the first few minutes to a plateau, see docs/reliability.md, hence half rather than less.)
Exit code 0 when flat and nothing died, 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from schemas.geometry import PAPER_SAMPLE_RATE

GEARMON = str(Path(sys.executable).with_name("gearmon"))
FS = PAPER_SAMPLE_RATE


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


CLOCK_TICK = os.sysconf("SC_CLK_TCK")


def _cpu_s(stat: str) -> float:
    fields = stat.rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLOCK_TICK  # utime, stime (fields 14, 15 of proc(5))


def cpu_seconds(pid: int) -> tuple[float, dict[str, float]] | None:
    """CPU seconds (user + system) used so far by ``pid``, and by its threads summed by thread name."""
    try:
        total = _cpu_s(Path(f"/proc/{pid}/stat").read_text())
        threads: dict[str, float] = {}
        for task in Path(f"/proc/{pid}/task").iterdir():
            try:
                stat = (task / "stat").read_text()
            except OSError:
                continue
            name = stat[stat.index("(") + 1:stat.rindex(")")]
            threads[name] = threads.get(name, 0.0) + _cpu_s(stat)
    except OSError:
        return None
    return total, threads


def slope_per_min(ts: list[float], ys: list[float]) -> float:
    """Least-squares slope of ys over ts (seconds), per minute."""
    if len(ts) < 2:
        return 0.0
    tm, ym = statistics.fmean(ts), statistics.fmean(ys)
    den = sum((t - tm) ** 2 for t in ts)
    return 60.0 * sum((t - tm) * (y - ym) for t, y in zip(ts, ys)) / den if den else 0.0


class Statuses:
    """The two newest statuses of every (gearbox, role), from a zenoh subscriber."""

    def __init__(self, session: zenoh.Session):
        self.latest: dict[tuple[str, str], list[dict]] = {}
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber("gearmon/*/status", self._on)

    def _on(self, sample) -> None:
        try:
            status = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        with self._lock:
            kept = self.latest.setdefault((status.get("gearbox"), status.get("role")), [])
            kept[:] = (kept + [status])[-2:]

    def get(self, gearbox: str, role: str) -> dict | None:
        with self._lock:
            kept = self.latest.get((gearbox, role))
            return kept[-1] if kept else None

    def lag(self, gearbox: str) -> float | None:
        """Samples the monitor is behind the simulator at the time of the monitor's newest status:
        the simulator's index is carried to that time at its own rate from its last two statuses
        (statuses are a second apart, so comparing them directly would mostly measure that)."""
        with self._lock:
            sims = list(self.latest.get((gearbox, "sim"), []))
            mons = list(self.latest.get((gearbox, "monitor"), []))
        if len(sims) < 2 or not mons or None in (sims[0].get("last_index"), sims[1].get("last_index"), mons[-1].get("last_index")):
            return None
        (a, b), m = sims, mons[-1]
        dt = b["wall_time_s"] - a["wall_time_s"]
        rate = (b["last_index"] - a["last_index"]) / dt if dt > 0 else 0.0
        return b["last_index"] + rate * (m["wall_time_s"] - b["wall_time_s"]) - m["last_index"]


def start(args: list[str], workdir: Path, name: str) -> subprocess.Popen:
    log = open(workdir / f"{name}.log", "wb")
    return subprocess.Popen([GEARMON, *args], stdout=log, stderr=log, stdin=subprocess.DEVNULL, cwd=workdir)


def prune_rotated(out_dir: Path, keep: int = 2) -> int:
    """Delete all but the newest ``keep`` rotated recording files; returns how many were deleted."""
    files = sorted(out_dir.glob("soak-*.mcap"))
    for f in files[:-keep]:
        f.unlink(missing_ok=True)
    return max(0, len(files) - keep)


def soak(duration: float, speed: float, gearboxes: int, period: float, workdir: Path, warmup: float = 0.5,
         say=print) -> dict:
    port = free_port()
    connect = ["--connect", f"tcp/127.0.0.1:{port}"]
    names = [f"gb-{i + 1}" for i in range(gearboxes)]
    record_dir = workdir / "recording"
    record_dir.mkdir(parents=True, exist_ok=True)
    procs: dict[str, subprocess.Popen] = {}
    samples: list[dict] = []
    deleted = 0
    procs["router"] = start(["router", "--listen", f"tcp/127.0.0.1:{port}"], workdir, "router")
    try:
        time.sleep(1.0)
        procs["monitor"] = start(["monitor", "--gearbox", "gb-*", "--state-dir", str(workdir / "state"), *connect],
                                 workdir, "monitor")
        procs["record"] = start(["record", "--out", str(record_dir / "soak.mcap"), "--rotate-size", "64",
                                 "--state-timeout", "0.2", *connect], workdir, "record")
        cfg = zenoh.Config()
        cfg.insert_json5("mode", '"client"')
        cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
        cfg.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(cfg) as session:
            statuses = Statuses(session)
            time.sleep(3.0)  # consumers subscribed before the first sample
            for i, g in enumerate(names):
                crack = ["--crack", "0.1", "--onset", f"{duration * speed / 2:g}"] if i == 0 else []
                procs[f"sim {g}"] = start(["sim", "--gearbox", g, "--speed", f"{speed:g}", "--seed", str(i), *crack,
                                           *connect], workdir, f"sim-{g}")
            started = time.monotonic()
            next_sample = started
            while (now := time.monotonic()) < started + duration:
                dead = [n for n, p in procs.items() if p.poll() is not None]
                if dead:
                    say(f"died: {dead}")
                    break
                if now >= next_sample:
                    row = {"t": now - started, "rss_mb": {n: rss_mb(p.pid) for n, p in procs.items()}, "lag": {},
                           "late": {}}
                    cpu = {n: cpu_seconds(p.pid) for n, p in procs.items()}
                    row["cpu_s"] = {n: c[0] for n, c in cpu.items() if c is not None}
                    row["threads_cpu_s"] = {n: c[1] for n, c in cpu.items() if c is not None}
                    for g in names:
                        sim, lag = statuses.get(g, "sim"), statuses.lag(g)
                        if lag is not None:
                            row["lag"][g] = lag
                        if sim:
                            row["late"][g] = sim["counters"].get("late_chunks", 0)
                            row.setdefault("sensor_s", {})[g] = (sim.get("last_index") or 0) / FS
                    deleted += prune_rotated(record_dir)
                    samples.append(row)
                    rss = " ".join(f"{n}={v:.0f}" for n, v in row["rss_mb"].items() if v is not None)
                    lag = " ".join(f"{g}={v / FS:.2f}s" for g, v in row["lag"].items())
                    total_cpu = " ".join(f"{n}={v:.0f}" for n, v in row["cpu_s"].items())
                    say(f"t={row['t']:6.1f}s  RSS MB {rss}  lag {lag}  CPU s {total_cpu}")
                    next_sample += period
                time.sleep(0.2)
            died = [n for n, p in procs.items() if p.poll() is not None]
            wall = time.monotonic() - started
            final = {g: statuses.get(g, "monitor") for g in names}
    finally:
        for name, p in reversed(list(procs.items())):
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        codes = {}
        for name, p in procs.items():
            try:
                codes[name] = p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait(10)
    return summarise(samples, duration, speed, names, died, codes, final, wall, deleted, warmup)


def summarise(samples, duration, speed, names, died, codes, final, wall, deleted, warmup) -> dict:
    warm = [s for s in samples if s["t"] >= duration * warmup]
    processes = sorted({n for s in samples for n in s["rss_mb"]})
    rss = {}
    for n in processes:
        pts = [(s["t"], s["rss_mb"][n]) for s in warm if s["rss_mb"].get(n) is not None]
        if not pts:
            continue
        ts, ys = zip(*pts)
        every = [s["rss_mb"][n] for s in samples if s["rss_mb"].get(n) is not None]
        rss[n] = {"start": every[0], "max_overall": max(every), "after_warmup": ys[0], "end": ys[-1],
                  "max": max(ys), "min": min(ys), "slope_mb_per_min": slope_per_min(ts, ys)}
    lag = {}
    for g in names:
        values = [s["lag"][g] / FS for s in warm if g in s["lag"]]
        if values:
            lag[g] = {"median_s": statistics.median(values), "max_s": max(values), "last_s": values[-1],
                      "slope_s_per_min": slope_per_min([s["t"] for s in warm if g in s["lag"]], values)}
    cpu = {}
    if len(samples) >= 2:  # from the first sample to the last: the start-up is left out
        first, last = samples[0], samples[-1]
        span = last["t"] - first["t"]
        for n in last.get("cpu_s", {}):
            if n in first.get("cpu_s", {}) and span > 0:
                threads = {name: (v - first["threads_cpu_s"][n].get(name, 0.0)) / span
                           for name, v in last["threads_cpu_s"][n].items()}
                cpu[n] = {"cores": (last["cpu_s"][n] - first["cpu_s"][n]) / span,
                          "threads_cores": dict(sorted(threads.items(), key=lambda kv: -kv[1])[:4])}
    sensor = [s.get("sensor_s", {}) for s in samples[-1:]]
    achieved = {g: (sensor[0].get(g, 0.0) / wall if sensor and wall else 0.0) for g in names}
    # The same between the first and the last sample that saw the gearbox: without the start-up.
    steady = {}
    for g in names:
        seen = [(s["t"], s["sensor_s"][g]) for s in samples if g in s.get("sensor_s", {})]
        if len(seen) >= 2 and seen[-1][0] > seen[0][0]:
            steady[g] = (seen[-1][1] - seen[0][1]) / (seen[-1][0] - seen[0][0])
    late = samples[-1]["late"] if samples else {}
    counters = {g: (final[g] or {}).get("counters", {}) for g in names}
    return {
        "duration_s": duration, "speed": speed, "warmup_fraction": warmup, "gearboxes": names, "samples": len(samples),
        "wall_s": wall, "died": died, "exit_codes": codes, "rss": rss, "lag": lag, "cpu": cpu,
        "achieved_speed": achieved, "steady_speed": steady, "late_chunks": late, "monitor_counters": counters,
        "recordings_deleted": deleted, "series": samples,
    }


def flat(summary: dict, limit_mb_per_min: float) -> bool:
    return all(abs(r["slope_mb_per_min"]) < limit_mb_per_min for r in summary["rss"].values())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=600.0, help="wall seconds (default 600)")
    parser.add_argument("--speed", type=float, default=10.0, help="multiple of real time of each simulator (default 10)")
    parser.add_argument("--gearboxes", type=int, default=3, help="simulated gearboxes (default 3)")
    parser.add_argument("--period", type=float, default=None, help="seconds between samples (default duration/60, 1..10)")
    parser.add_argument("--warmup", type=float, default=0.5,
                        help="fraction of the run before memory is judged (default 0.5)")
    parser.add_argument("--flat-mb-per-min", type=float, default=1.0,
                        help="largest RSS slope after warm-up still called flat (default 1 MB/min)")
    parser.add_argument("--json", type=Path, default=None, help="also write the summary here")
    parser.add_argument("--workdir", type=Path, default=None, help="keep logs and state here (default: a temp dir)")
    args = parser.parse_args(argv)
    if args.duration <= 0 or args.speed <= 0 or args.gearboxes < 1 or not 0 <= args.warmup < 1:
        parser.error("--duration and --speed must be > 0, --gearboxes at least 1, --warmup in [0, 1)")
    period = args.period or min(10.0, max(1.0, args.duration / 60))
    workdir = args.workdir or Path(tempfile.mkdtemp(prefix="gearmon-soak-"))
    workdir.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0]
    summary = soak(args.duration, args.speed, args.gearboxes, period, workdir, args.warmup)
    summary["load_average_at_start"] = load
    summary["flat"] = flat(summary, args.flat_mb_per_min)
    print(json.dumps({k: v for k, v in summary.items() if k != "series"}, indent=2))
    if args.json:
        args.json.write_text(json.dumps(summary, indent=2))
    if args.workdir is None:
        shutil.rmtree(workdir, ignore_errors=True)
    ok = summary["flat"] and not summary["died"]
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
