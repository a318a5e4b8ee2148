"""Cost of the viewer, each case beside its baseline in the same run.

Run: .venv/bin/python bench/view.py [--repeats 7] [--seconds 10]

1. Zenoh-callback side: ``Inbox.offer`` (what the subscriber callback does per message) against a
   bare ``deque.append`` -- the viewer's whole cost on the pipeline's threads.
2. Viewer loop: ``RerunView.handle`` on one simulated second of traffic per gearbox (100 chunks of
   308 samples, 100 tach messages, 11 windows of features and three chart points each) against
   decoding the same messages only; reported as the multiple of real time one core sustains.
3. Raw trace: the viewer's min/max envelope (50 samples a point), sent in 0.1 s columns and, to
   show what batching buys, per chunk, against sending every sample in columns; time and .rrd
   bytes per sensor second.

Every case is timed ``repeats`` times, interleaved with its baseline; the report gives medians, the
spread (min..max) and the ratio of the medians.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections import deque
from pathlib import Path

import numpy as np
import rerun as rr

from schemas import accel_chunk
from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_WINDOW
from schemas.messages import ChartPoint, FeatureSample, Tach
from services.settings import ViewConfig
from services.viewer.entities import SENSOR_TIME
from services.viewer.inbox import Inbox
from services.viewer.rerun_view import RerunView
from services.viewer.sinks import Sinks, new_recording

FS, CHUNK, WINDOW = PAPER_SAMPLE_RATE, 308, PAPER_WINDOW


def traffic(seconds: int) -> list[tuple[str, bytes]]:
    rng = np.random.default_rng(0)
    n = int(seconds * FS)
    t = np.arange(n) / FS
    x = (0.08 * np.sin(2 * np.pi * 308 * t) + 0.03 * rng.standard_normal(n)).astype(np.float32)
    out = []
    for i in range(0, n, CHUNK):
        pulses = [k for k in range(i, i + CHUNK) if k % 1400 == 0]
        out.append(("gearmon/gb1/tach", Tach(gearbox="gb1", sample_rate=FS, block_start_index=i,
                                             block_end_index=i + CHUNK, pulse_indices=pulses).model_dump_json().encode()))
        out.append(("gearmon/gb1/accel", accel_chunk.encode(i, FS, i / FS, x[i : i + CHUNK])))
        if (i + CHUNK) % WINDOW < CHUNK and i + CHUNK >= WINDOW:
            w = (i + CHUNK) // WINDOW - 1
            start, end = w * WINDOW / FS, (w + 1) * WINDOW / FS
            out.append(("gearmon/gb1/feature", FeatureSample(
                gearbox="gb1", window_index=w, window_start_index=w * WINDOW, window_start_s=start,
                window_end_s=end, phase="monitoring", values={"std": 0.078}).model_dump_json().encode()))
            for chart in ("shewhart", "ewma", "cusum"):
                out.append((f"gearmon/gb1/chart/{chart}", ChartPoint(
                    gearbox="gb1", chart=chart, feature="std", window_index=w, window_start_s=start,
                    window_end_s=end, x=0.078, statistic=0.078, cl=0.078, ucl=0.08, lcl=0.076,
                    out_of_control=False).model_dump_json().encode()))
    return out


def spread(values: list[float], unit: float = 1.0, fmt: str = "{:.3g}") -> str:
    med = statistics.median(values) * unit
    return f"{fmt.format(med)} ({fmt.format(min(values) * unit)}..{fmt.format(max(values) * unit)})"


def bench_offer(repeats: int, n: int = 200_000) -> None:
    inbox_times, deque_times = [], []
    for _ in range(repeats):
        inbox = Inbox({"events": n, "raw": n})
        t0 = time.perf_counter()
        for i in range(n):
            inbox.offer("raw", i)
        inbox_times.append((time.perf_counter() - t0) / n)
        d: deque = deque()
        t0 = time.perf_counter()
        for i in range(n):
            d.append(i)
        deque_times.append((time.perf_counter() - t0) / n)
    ratio = statistics.median(inbox_times) / statistics.median(deque_times)
    print(f"1. per message on the Zenoh thread: Inbox.offer {spread(inbox_times, 1e6)} us, "
          f"deque.append {spread(deque_times, 1e6)} us; ratio {ratio:.1f}x")


def _view_once(messages, tmp: Path, i: int) -> float:
    config = ViewConfig(sink="none", save=tmp / f"view-{i}.rrd")
    rec = new_recording()
    sinks = Sinks(rec, config)
    view = RerunView(rec, config)
    t0 = time.perf_counter()
    for key, payload in messages:
        view.handle(key, payload)
    view.finish()
    elapsed = time.perf_counter() - t0
    sinks.close()
    return elapsed


def _decode_once(messages) -> float:
    t0 = time.perf_counter()
    for key, payload in messages:
        if key.endswith("/accel"):
            accel_chunk.decode(payload)
        elif key.endswith("/tach"):
            Tach.model_validate_json(payload)
        elif key.endswith("/feature"):
            FeatureSample.model_validate_json(payload)
        else:
            ChartPoint.model_validate_json(payload)
    return time.perf_counter() - t0


def bench_view(repeats: int, seconds: int, tmp: Path) -> None:
    messages = traffic(seconds)
    _view_once(messages[:400], tmp, -1)  # warm-up: first imports and Rerun's batcher
    view_times, decode_times = [], []
    for i in range(repeats):
        view_times.append(_view_once(messages, tmp, i) / seconds)
        decode_times.append(_decode_once(messages) / seconds)
    speed = [1.0 / t for t in view_times]
    ratio = statistics.median(view_times) / statistics.median(decode_times)
    print(f"2. per sensor second of one gearbox ({len(messages) // seconds} messages): RerunView.handle "
          f"{spread(view_times, 1e3)} ms, decoding alone {spread(decode_times, 1e3)} ms; ratio {ratio:.1f}x; "
          f"one core keeps up with {statistics.median(speed):.0f}x real time ({min(speed):.0f}..{max(speed):.0f})")


def _trace_once(messages, tmp: Path, name: str, batch: float | None) -> tuple[float, int]:
    """The viewer's envelope path (RerunView on accel chunks, batched every ``batch`` sensor s), or
    with ``batch`` None the naive one: every sample of every chunk in one column."""
    path = tmp / f"{name}.rrd"
    config = ViewConfig(sink="none", save=path, trace_batch=batch or 0.0, spectrum_period=1e9)
    rec = new_recording()
    sinks = Sinks(rec, config)
    view = RerunView(rec, config)
    t0 = time.perf_counter()
    for key, payload in messages:
        if batch is not None:
            view.handle(key, payload)
            continue
        chunk = accel_chunk.decode(payload)
        idx = np.arange(chunk.first_index, chunk.first_index + chunk.samples.size)
        rec.send_columns("/raw", indexes=[rr.TimeColumn(SENSOR_TIME, duration=idx / FS)],
                         columns=rr.Scalars.columns(scalars=chunk.samples))
    view.finish()
    rec.flush()
    elapsed = time.perf_counter() - t0
    sinks.close()
    return elapsed, path.stat().st_size


def bench_trace(repeats: int, seconds: int, tmp: Path) -> None:
    messages = [m for m in traffic(seconds) if m[0].endswith("/accel")]
    cases = {"every sample": None, "envelope, per chunk": 0.0, "envelope, 0.1 s columns": 0.1}
    times = {name: [] for name in cases}
    sizes = {name: [] for name in cases}
    for i in range(repeats):
        for name, batch in cases.items():
            t, b = _trace_once(messages, tmp, f"{i}-{batch}", batch)
            times[name].append(t / seconds)
            sizes[name].append(b / seconds)
    base = statistics.median(times["every sample"])
    base_size = statistics.median(sizes["every sample"])
    print("3. raw trace per sensor second (envelope: 50 samples a point, 1 232 points/s against 30 800):")
    for name in cases:
        t, b = statistics.median(times[name]), statistics.median(sizes[name])
        print(f"   {name:24} {spread(times[name], 1e3)} ms, {b / 1e3:.0f} kB; "
              f"time {t / base:.2f}x, size {b / base_size:.2f}x of every sample")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--seconds", type=int, default=10, help="sensor seconds of traffic per run")
    args = parser.parse_args()
    print(f"bench/view.py: {args.repeats} repeats, {args.seconds} sensor seconds; median (min..max)")
    with tempfile.TemporaryDirectory() as tmp:
        bench_offer(args.repeats)
        bench_view(args.repeats, args.seconds, Path(tmp))
        bench_trace(args.repeats, args.seconds, Path(tmp))


if __name__ == "__main__":
    main()
