"""`gearmon analyze` on measurement files, beside analyze of an MCAP recording of the same samples.

Run: .venv/bin/python bench/measurements.py [--repeats 5] [--seconds 60] [--channels 1]

The same --seconds of a 30.8 kHz signal (mesh harmonics plus noise, as bench/record.py) written as
an MCAP recording (10 ms accel chunks, as the simulator publishes them), a CSV with a header row
(6 decimals), the same CSV gzipped, a float32 WAV and a float64 .npy; each analysed by the same
function (services.tools.analysis.analyze / analyze_file: read, chunk codec, GearboxStream,
ConditionMonitor; std with Shewhart + EWMA + CUSUM, a given baseline), interleaved over the
repeats. x real time = signal seconds (per channel, summed over channels) / CPU seconds of this
process (time.process_time: on a shared machine wall time mostly measures the wait for a core).
Medians with (min-max).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import gzip  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from schemas import accel_chunk, keys  # noqa: E402
from schemas.recording import channel_spec_for  # noqa: E402
from services.recording.writer import RecordingWriter  # noqa: E402

FS = 30800.0
CHUNK = 308


def signal_samples(n: int, channels: int, seed: int = 0) -> np.ndarray:
    """Mesh harmonics plus noise at the simulator's level, rounded to what a 6-decimal CSV holds."""
    t = np.arange(n) / FS
    rng = np.random.default_rng(seed)
    clean = 0.08 * np.sin(2 * np.pi * 308 * t) + 0.04 * np.sin(2 * np.pi * 924 * t + 0.3)
    x = clean[:, None] + np.sqrt(0.001) * rng.standard_normal((n, channels))
    return np.round(x, 6)


def write_files(tmp: Path, x: np.ndarray) -> dict[str, Path]:
    from scipy.io import wavfile

    files = {}
    mcap = files["MCAP recording (baseline)"] = tmp / "run.mcap"
    writer = RecordingWriter(mcap, compression="none")
    for j in range(x.shape[1]):
        spec = channel_spec_for(keys.accel(f"run.ch{j}"))
        for first in range(0, len(x), CHUNK):
            payload = accel_chunk.encode(first, FS, first / FS, x[first:first + CHUNK, j])
            writer.write(spec, payload, log_time=first, publish_time=first)
    writer.close()
    header = ",".join(f"ch{j}" for j in range(x.shape[1]))
    csv = files["CSV, header row"] = tmp / "run.csv"
    np.savetxt(csv, x, delimiter=",", header=header, comments="", fmt="%.6f")
    gz = files["CSV gzipped"] = tmp / "run.csv.gz"
    with open(csv, "rb") as src, gzip.open(gz, "wb", compresslevel=6) as dst:
        dst.write(src.read())
    wav = files["WAV float32"] = tmp / "run.wav"
    wavfile.write(wav, int(FS), x.astype(np.float32))
    npy = files[".npy float64 (memory map)"] = tmp / "run.npy"
    np.save(npy, x)
    return files


def median_spread(values: list[float]) -> str:
    return f"{statistics.median(values):,.0f} ({min(values):,.0f}-{max(values):,.0f})"


def main() -> int:
    from diagnostics.baseline import Baseline
    from diagnostics.monitor import MonitorConfig
    from services.tools.analysis import analyze, analyze_file
    from services.settings import FileSource

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seconds", type=float, default=60.0, help="seconds of signal per channel")
    parser.add_argument("--channels", type=int, default=1)
    args = parser.parse_args()
    n = int(args.seconds * FS) // CHUNK * CHUNK
    x = signal_samples(n, args.channels)
    config = MonitorConfig(sample_rate=FS)
    baseline = Baseline.given(mu0=float(np.std(x[:2800, 0], ddof=1)), sigma=0.0028)
    with tempfile.TemporaryDirectory() as d:
        files = write_files(Path(d), x)
        rates: dict[str, list[float]] = {name: [] for name in files}
        alarms: dict[str, int] = {}
        for _ in range(args.repeats):
            for name, path in files.items():
                started = time.process_time()
                if path.suffix == ".mcap":
                    a = analyze(path, config, baseline)
                else:
                    a = analyze_file(FileSource(file=path, sample_rate=FS, gearbox="run"), config, baseline)
                cpu = time.process_time() - started
                assert sum(g.samples for g in a.gearboxes.values()) == n * args.channels, name
                rates[name].append(a.sensor_seconds() / cpu)
                alarms[name] = sum(len(g.alarms) for g in a.gearboxes.values())
        sizes = {name: path.stat().st_size / 1e6 for name, path in files.items()}
    base = statistics.median(rates["MCAP recording (baseline)"])
    print(f"analyze: {args.seconds:g} s x {args.channels} channel(s) at 30.8 kHz (std, Shewhart + EWMA + CUSUM), "
          f"{args.repeats} repeats, CPU time")
    print("| file | size (MB) | x real time | against MCAP | alarms |")
    print("| --- | --- | --- | --- | --- |")
    for name in files:
        print(f"| {name} | {sizes[name]:.1f} | {median_spread(rates[name])} | "
              f"{statistics.median(rates[name]) / base:.2f} | {alarms[name]} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
