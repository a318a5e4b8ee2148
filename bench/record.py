"""Recording benchmarks, each beside its baseline in the same run.

Run: .venv/bin/python bench/record.py [--repeats 5] [--seconds 20] [--streams 25,50,100,200] [--skip-zenoh]

1. Compression: the traffic of one gearbox (10 ms float32 accel chunks, tach, features, chart
   points, status) written to MCAP with none / lz4 / zstd chunks: MB/s and compression ratio.
2. Write path: the recorder's loop body (Recorder.write_many + tick: publish time from each
   message, channel lookup, MCAP records, chunking, index, time-bound flush), RecordingWriter.write
   per message (none / lz4 / zstd) and the mcap Writer's own add_message path, each right after a
   raw file write of the same payload bytes (interleaved repeats; the ratio of each pair too).
3. Recorder capacity: N simulated 30.8 kHz gearboxes (accel + tach, 100 chunks/s each) published
   over a real Zenoh router to a `gearmon record` process for a few seconds; the file is read
   back and every stream checked for missing chunks. Largest N with zero loss.
4. analyze: one stream of --seconds of signal analysed from a recording, against the
   ConditionMonitor fed the same samples as one array (the diagnostics core alone); x real time.
Reports medians with (min-max) over the repeats. The in-process comparisons (1, 2, 4) are timed in
CPU time of this process (time.process_time): on a shared, overloaded machine wall time mostly
measures the wait for a core. The capacity (3) is wall time, as real time is what it is about.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import signal  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from schemas import accel_chunk, keys  # noqa: E402
from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_WINDOW  # noqa: E402
from schemas.messages import ChartPoint, FeatureSample, NodeStatus, Tach  # noqa: E402
from schemas.recording import channel_spec_for  # noqa: E402
from services.recording.reader import RecordingReader  # noqa: E402
from services.recording.writer import COMPRESSIONS, RecordingWriter  # noqa: E402

FS = PAPER_SAMPLE_RATE
CHUNK = 308  # 10 ms, the simulator's default
WINDOW = PAPER_WINDOW


def signal_samples(n: int, seed: int = 0) -> np.ndarray:
    """Mesh harmonics plus measurement noise at the simulator's level (SNR about 12 dB)."""
    t = np.arange(n) / FS
    rng = np.random.default_rng(seed)
    clean = 0.08 * np.sin(2 * np.pi * 308 * t) + 0.04 * np.sin(2 * np.pi * 924 * t + 0.3)
    return clean + np.sqrt(0.001) * rng.standard_normal(n)


def gearbox_traffic(seconds: float, gearbox: str = "gb1", seed: int = 0) -> list[tuple[str, bytes, int, int]]:
    """(key, payload, log_time, publish_time) of one gearbox, as the recorder would receive it."""
    n = int(seconds * FS) // CHUNK * CHUNK
    x = signal_samples(n, seed)
    out = []
    t0 = 1_800_000_000 * 10**9
    for start in range(0, n, CHUNK):
        sensor = round(start / FS * 1e9)
        pulses = [p for p in range(start - start % 1400, start + CHUNK, 1400) if p >= start]
        out.append((keys.tach(gearbox), Tach(gearbox=gearbox, sample_rate=FS, block_start_index=start,
                                             block_end_index=start + CHUNK, pulse_indices=pulses).model_dump_json().encode(),
                    t0 + sensor, sensor))
        out.append((keys.accel(gearbox), accel_chunk.encode(start, FS, start / FS, x[start:start + CHUNK]), t0 + sensor, sensor))
        end = start + CHUNK
        if end // WINDOW > start // WINDOW:  # a window completed: its feature and three chart points
            w = end // WINDOW - 1
            ws, we = w * WINDOW / FS, (w + 1) * WINDOW / FS
            value = float(np.std(x[w * WINDOW:(w + 1) * WINDOW], ddof=1))
            out.append((keys.feature(gearbox), FeatureSample(
                gearbox=gearbox, window_index=w, window_start_index=w * WINDOW, window_start_s=ws, window_end_s=we,
                phase="monitoring", values={"std": value}).model_dump_json().encode(), t0 + sensor, round(we * 1e9)))
            for chart in ("shewhart", "ewma", "cusum"):
                out.append((keys.chart(gearbox, chart), ChartPoint(
                    gearbox=gearbox, chart=chart, feature="std", window_index=w, window_start_s=ws, window_end_s=we,
                    x=value, statistic=value, cl=0.0784, ucl=0.0869, lcl=0.0699, out_of_control=False,
                ).model_dump_json().encode(), t0 + sensor, round(we * 1e9)))
        if end // int(FS) > start // int(FS):
            out.append((keys.status(gearbox), NodeStatus(
                gearbox=gearbox, node="monitor-bench", role="monitor", state="monitoring",
                counters={"chunks": start // CHUNK}, wall_time_s=(t0 + sensor) / 1e9).model_dump_json().encode(),
                t0 + sensor, t0 + sensor))
    return out


def median_spread(values: list[float]) -> str:
    return f"{statistics.median(values):.1f} ({min(values):.1f}-{max(values):.1f})"


def write_mcap(path: Path, traffic, compression: str, packed: bool = True) -> float:
    """RecordingWriter.write, one call per message (what `gearmon recover` does); ``packed=False``:
    through the mcap Writer's own add_message (the path before the ChunkBuffer)."""
    specs = {}
    started = time.process_time()
    writer = RecordingWriter(path, compression=compression, packed=packed)
    for key, payload, log_time, publish_time in traffic:
        spec = specs.get(key) or specs.setdefault(key, channel_spec_for(key))
        writer.write(spec, payload, log_time=log_time, publish_time=publish_time)
    writer.close()
    return time.process_time() - started


def write_recorder(path: Path, traffic, batch: int, traffic_clock: bool = False) -> float:
    """The recorder's loop body without Zenoh: ``batch`` messages from the inbox at a time through
    Recorder.write_many (publish time read from each message, channel lookup, MCAP records), then
    the time-bound flush (tick) on time.monotonic(), as the recorder node's loop (services/nodes/record.py) does: at full
    speed chunks close on size. ``traffic_clock``: tick on the traffic's own time instead, a flush
    per second of traffic, as when the same messages arrive in real time."""
    from services.settings.record import RecordConfig
    from services.recording.recorder import Recorder
    from services.recording.writer import Received

    items = [Received(key, payload, "", log_time) for key, payload, log_time, _ in traffic]
    batches = [items[i:i + batch] for i in range(0, len(items), batch)]
    clock = [(messages[0].log_time - items[0].log_time) / 1e9 for messages in batches]
    started = time.process_time()
    recorder = Recorder(RecordConfig(out=path))
    for at, messages in zip(clock, batches):
        now = at if traffic_clock else time.monotonic()
        recorder.write_many(messages, now)
        recorder.tick(now)
    recorder.close()
    return time.process_time() - started


def write_raw(path: Path, traffic) -> float:
    started = time.process_time()
    with open(path, "wb") as f:
        for _, payload, _, _ in traffic:
            f.write(payload)
    return time.process_time() - started


# name -> (label, function(path, traffic) -> CPU seconds), in the order they run in each repeat
WRITE_PATHS = {
    "recorder": ("Recorder.write_many + tick, 512 messages a batch (the recorder's loop body, inbox full), none",
                 lambda path, traffic: write_recorder(path, traffic, 512)),
    "recorder64": ("Recorder.write_many + tick, 64 messages a batch, none",
                   lambda path, traffic: write_recorder(path, traffic, 64)),
    "recorder-1s": ("Recorder.write_many + tick, 512 a batch, a flush per second of traffic (20 chunks), none",
                    lambda path, traffic: write_recorder(path, traffic, 512, traffic_clock=True)),
    "recorder1": ("Recorder.write + tick, one message a call, none", lambda path, traffic: write_recorder(path, traffic, 1)),
    **{c: (f"RecordingWriter.write, {c}", lambda path, traffic, c=c: write_mcap(path, traffic, c)) for c in COMPRESSIONS},
    "unpacked": ("RecordingWriter.write through mcap Writer.add_message (packed=False), none",
                 lambda path, traffic: write_mcap(path, traffic, "none", packed=False)),
}


def bench_writer(tmp: Path, repeats: int, seconds: float) -> None:
    traffic = gearbox_traffic(seconds)
    payload_mb = sum(len(p) for _, p, _, _ in traffic) / 1e6
    accel_mb = sum(len(p) for k, p, _, _ in traffic if k.endswith("/accel")) / 1e6
    print(f"traffic: {seconds:g} s of one gearbox, {len(traffic)} messages, {payload_mb:.2f} MB "
          f"({accel_mb / payload_mb:.0%} accel)")
    rates: dict[str, list[float]] = {"raw": []} | {name: [] for name in WRITE_PATHS}
    ratios: dict[str, list[float]] = {name: [] for name in WRITE_PATHS}
    sizes = {}
    for _ in range(repeats):
        for name, (_, write) in WRITE_PATHS.items():
            # a raw write right before each path: the ratio of each pair, beside the ratio of medians
            raw = payload_mb / write_raw(tmp / "raw.bin", traffic)
            rates["raw"].append(raw)
            path = tmp / f"{name}.mcap"
            rate = payload_mb / write(path, traffic)
            rates[name].append(rate)
            ratios[name].append(rate / raw)
            sizes[name] = path.stat().st_size
    raw = statistics.median(rates["raw"])
    print("| write path | MB/s of payload | ratio to raw (of medians) | ratio to the raw write before it, median (min-max) | payload / file |")
    print("| --- | --- | --- | --- | --- |")
    print(f"| raw file write of the payloads | {median_spread(rates['raw'])} | 1.00 | 1.00 | 1.00 |")
    for name, (label, _) in WRITE_PATHS.items():
        r = statistics.median(rates[name])
        spread = f"{statistics.median(ratios[name]):.2f} ({min(ratios[name]):.2f}-{max(ratios[name]):.2f})"
        print(f"| {label} | {median_spread(rates[name])} | {r / raw:.2f} | {spread} | {payload_mb * 1e6 / sizes[name]:.3f} |")
    # accel alone: what compression does to float32 vibration
    accel = [t for t in traffic if t[0].endswith("/accel")]
    write_mcap(tmp / "accel-none.mcap", accel, "none")
    for compression in ("lz4", "zstd"):
        path = tmp / f"accel-{compression}.mcap"
        write_mcap(path, accel, compression)
        print(f"accel chunks alone, {compression}: file {path.stat().st_size / 1e6:.3f} MB vs none "
              f"{(tmp / 'accel-none.mcap').stat().st_size / 1e6:.3f} MB")


def bench_recorder(tmp: Path, stream_counts: list[int], seconds: float = 4.0) -> None:
    import zenoh

    from services.nodes.session import open_session
    from services.settings.zenoh import zenoh_config
    from services.nodes.up import free_port

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    print(f"\nrecorder capacity: N gearboxes x (accel 1 280 B + tach) every 10 ms for {seconds:g} s, "
          f"`gearmon record` in its own process")
    print("| streams | messages/s offered | MB/s offered | publisher kept pace | recorded | lost chunks |")
    print("| --- | --- | --- | --- | --- | --- |")
    chunk = accel_chunk.encode(0, FS, 0.0, signal_samples(CHUNK))
    with open_session(zenoh_config(mode="router", listen=[endpoint])), \
            open_session(zenoh_config(connect=[endpoint])) as session:
        for n in stream_counts:
            out = tmp / f"cap-{n}.mcap"
            rec = subprocess.Popen([sys.executable, "-m", "services.cli", "record", "--connect", endpoint, "--out", str(out),
                                    "--state-timeout", "0"], cwd=ROOT, stderr=subprocess.DEVNULL)
            try:
                deadline = time.monotonic() + 30
                while not list(session.liveliness().get("gearmon/node/record/*", timeout=0.5)):
                    if time.monotonic() > deadline:
                        raise RuntimeError("the recorder did not come up")
                reliable = dict(congestion_control=zenoh.CongestionControl.BLOCK, reliability=zenoh.Reliability.RELIABLE)
                pubs = [(session.declare_publisher(keys.accel(f"cap{i}"), **reliable),
                         session.declare_publisher(keys.tach(f"cap{i}"), **reliable)) for i in range(n)]
                while not all(a.matching_status.matching for a, _ in pubs):  # routes in place
                    if time.monotonic() > deadline:
                        raise RuntimeError("the recorder's subscription never matched")
                    time.sleep(0.02)
                time.sleep(0.2)
                ticks = int(seconds * 100)
                header = np.frombuffer(chunk, accel_chunk.HEADER_DTYPE, count=1).copy()
                body = chunk[accel_chunk.HEADER_SIZE:]
                start, late = time.monotonic(), 0
                for k in range(ticks):
                    header["first_index"] = k * CHUNK
                    payload = header.tobytes() + body
                    tach = b'{"schema_version":1,"gearbox":"x","sample_rate":30800.0,"block_start_index":%d,"block_end_index":%d,"pulse_indices":[]}' % (k * CHUNK, (k + 1) * CHUNK)
                    for accel_pub, tach_pub in pubs:
                        tach_pub.put(tach)
                        accel_pub.put(payload)
                    delay = start + (k + 1) / 100 - time.monotonic()
                    if delay > 0:
                        time.sleep(delay)
                    elif delay < -0.05:
                        late += 1
                elapsed = time.monotonic() - start
                time.sleep(1.0)
                rec.send_signal(signal.SIGINT)
                rec.wait(60)
                for a, t in pubs:
                    a.undeclare()
                    t.undeclare()
            finally:
                if rec.poll() is None:
                    rec.kill()
                    rec.wait()
            got: dict[str, list[int]] = {}
            for m in RecordingReader(out).messages():
                if m.topic.endswith("/accel"):
                    got.setdefault(m.topic, []).append(accel_chunk.decode(m.data).first_index)
            lost = sum(ticks - len(set(got.get(keys.accel(f"cap{i}"), []))) for i in range(n))
            offered = 2 * n * ticks / elapsed
            mb = n * ticks * (len(chunk) + 120) / elapsed / 1e6
            kept = "yes" if elapsed <= seconds * 1.05 else f"no ({seconds / elapsed:.0%} of real time)"
            print(f"| {n} | {offered:,.0f} | {mb:.1f} | {kept} | {sum(len(v) for v in got.values())} | {lost} |", flush=True)
            out.unlink()


def bench_analyze(tmp: Path, repeats: int, seconds: float) -> None:
    from diagnostics.baseline import Baseline
    from diagnostics.monitor import ConditionMonitor, MonitorConfig
    from services.tools.analysis import analyze

    traffic = [t for t in gearbox_traffic(seconds) if t[0].endswith(("/accel", "/tach"))]
    path = tmp / "analyze.mcap"
    write_mcap(path, traffic, "none")
    x = signal_samples(int(seconds * FS) // CHUNK * CHUNK)
    baseline = Baseline.given(mu0=float(np.std(x[:WINDOW], ddof=1)), sigma=0.0028)
    core, offline = [], []
    for _ in range(repeats):
        started = time.process_time()
        ConditionMonitor(MonitorConfig(), baseline=baseline).push(0, x)
        core.append(seconds / (time.process_time() - started))
        started = time.process_time()
        a = analyze(path, MonitorConfig(), baseline)
        offline.append(a.sensor_seconds() / (time.process_time() - started))
    print(f"\nanalyze: {seconds:g} s of one 30.8 kHz stream (std, Shewhart + EWMA + CUSUM), {repeats} repeats")
    print("| path | x real time | ratio |")
    print("| --- | --- | --- |")
    print(f"| ConditionMonitor.push, one array (the core alone) | {median_spread(core)} | 1.00 |")
    print(f"| gearmon analyze (read MCAP, decode, GearboxStream, core) | {median_spread(offline)} | "
          f"{statistics.median(offline) / statistics.median(core):.2f} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=20.0, help="seconds of signal for the writer and analyze")
    parser.add_argument("--streams", default="25,50,100,200", help="stream counts for the recorder capacity")
    parser.add_argument("--skip-zenoh", action="store_true", help="skip the recorder capacity over Zenoh")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        bench_writer(tmp, args.repeats, args.seconds)
        bench_analyze(tmp, args.repeats, args.seconds)
        if not args.skip_zenoh:
            bench_recorder(tmp, [int(s) for s in args.streams.split(",")])
    print(f"\nload average {os.getloadavg()[0]:.1f}; {json.dumps({'repeats': args.repeats, 'seconds': args.seconds})}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
