"""How well the derived tach (diagnostics.tachless) knows the shaft angle: against the simulator's.

The simulated gearbox's pinion angle is the trapezoidal integral of its speed schedule, sample by
sample (gearmodel.gearbox; its tach pulses are where that angle passes a whole revolution, which
this module checks before it measures anything). Scenarios, each simulated once (the clean signal
is deterministic) and run with independent noise realisations at the paper's noise variance:

- steady: 22 Hz (the paper's rig);
- run-up: 10 to 22 Hz in 8 s, raised cosine, the load stepping from 60 % to 100 % halfway, 2 s hold
  (study.runup's quick run-up); the tracker is given 10 Hz, the speed the run-up starts from;
- fluctuation: 22 Hz x (1 + a sin(2 pi f t)), the simulator's own speed fluctuation, for a few
  (a, f), one of them faster than the tracker's bandwidth (half the shaft speed: 11 Hz);
- noise: steady, with the noise variance raised until the harmonic is lost (the limit of the SNR).

Per run: the derived angle minus the true one over the locked samples, its constant removed (the
derived angle's zero is arbitrary: where the lock began, modulo one tooth), as RMS and max in
degrees of shaft and in samples (the angle error times the samples per revolution at that moment);
the time to the first angle; lost locks. Each figure is given as the median and the range over the
runs. The tracker follows the strongest harmonic (its default) and, beside it, the first mesh
harmonic alone.

    python -m study.tachless [--runs 10] [--seed 0] [--out tachless.json]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time

import numpy as np

from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_TEETH
from study.cases import noise_rng, read_only

FS = PAPER_SAMPLE_RATE
SECONDS = 6.0  # of the steady and fluctuating scenarios
FLUCTUATIONS = ((0.01, 1.0), (0.02, 2.0), (0.05, 0.5), (0.01, 15.0))  # (fraction, Hz)
NOISE_VARS = (0.001, 0.01, 0.1, 1.0, 10.0)
PAPER_NOISE_VAR = 0.001


def _trapezoid_angle(speed: np.ndarray, fs: float, start: float) -> np.ndarray:
    """Revolutions at each sample: the simulator's rule, theta[n] = theta[n-1] + (s[n-1] + s[n]) / 2 fs,
    from the speed ``start`` held before sample 0."""
    prev = np.concatenate([[start], speed[:-1]])
    return np.cumsum(0.5 * (prev + speed) / fs)


@functools.lru_cache(maxsize=16)
def simulate(kind: str, a: float = 0.0, f: float = 1.0):
    """(clean signal, true angle in revolutions, true speed in Hz, the simulator's tach pulses, the
    speed the tracker is told) of one scenario, read-only."""
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters
    from study.runup import schedules

    params = GearParameters()
    if kind == "runup":
        ramp_s, hold_s = 8.0, 2.0
        speed_of, load = schedules(ramp_s, params.motor_torque)
        gb = Gearbox(params, speed=speed_of, torque=load)
        n = int((ramp_s + hold_s) * gb.fs)
        told = float(speed_of(np.zeros(1))[0])
    else:
        gb = Gearbox(params, speed_fluctuation=a, fluctuation_hz=f) if a else Gearbox(params)
        n = int(SECONDS * gb.fs)
        told = params.shaft_hz
        if a:
            def speed_of(t):
                return params.shaft_hz * (1.0 + a * np.sin(2.0 * np.pi * f * t))
        else:
            def speed_of(t):
                return np.full(np.shape(t), params.shaft_hz)
    block = gb.generate(n)
    t = np.arange(n) / gb.fs
    speed = speed_of(t)
    speed0 = float(speed_of(np.zeros(1))[0])
    # The simulator's angle at sample -1 is -speed0 / fs revolutions (held speed before t = 0).
    angle = _trapezoid_angle(speed, gb.fs, speed0) - speed0 / gb.fs
    # The check that this is the simulator's angle: its tach pulses are where it passes whole turns.
    pulses = np.flatnonzero(np.diff(np.floor(np.concatenate([[-speed0 / gb.fs], angle]) + 1e-9)) > 0)
    if not np.array_equal(pulses, block.tach_indices):
        raise AssertionError(f"{kind}: the angle's revolutions are not the simulator's tach pulses")
    tach = block.tach_indices
    return read_only(block.clean), read_only(angle), read_only(speed), read_only(tach, np.int64), told


def track(x: np.ndarray, told_hz: float, harmonic: int | None, chunk: int = 308):
    """Push x through a tracker in chunks (the simulator's 10 ms); (tracker, segments)."""
    from diagnostics.tachless import TachlessTracker

    tracker = TachlessTracker(FS, PAPER_TEETH, told_hz, harmonic=harmonic)
    segments = []
    for start in range(0, x.size, chunk):
        segments += tracker.push(start, x[start : start + chunk])
    return tracker, segments


def errors(segments, angle: np.ndarray, speed: np.ndarray) -> dict:
    """The angle error of one run over its locked samples (see the module docstring)."""
    locked = [s for s in segments if s.locked]
    if not locked:
        return {"locked": False}
    # Each lock has its own zero; a new lock follows samples passed on without an angle.
    lock, locks = 0, []
    for before, s in zip([None, *segments[:-1]], segments):
        if s.locked:
            lock += before is not None and not before.locked
            locks.append(np.full(len(s.samples), lock))
    per_sample = np.concatenate(locks)
    idx = np.concatenate([np.arange(s.first_index, s.first_index + len(s.samples)) for s in locked])
    raw = np.concatenate([s.angle for s in locked]) - angle[idx]
    error = np.empty_like(raw)
    for k in np.unique(per_sample):
        mine = per_sample == k
        error[mine] = raw[mine] - raw[mine].mean()
    samples_per_rev = FS / speed[idx]
    return {
        "locked": True,
        "rms_deg": float(360 * np.sqrt(np.mean(error**2))),
        "max_deg": float(360 * np.max(np.abs(error))),
        "rms_samples": float(np.sqrt(np.mean((error * samples_per_rev) ** 2))),
        "max_samples": float(np.max(np.abs(error * samples_per_rev))),
        "first_angle_s": float(idx[0] / FS),
        "locked_fraction": float(idx.size / angle.size),
    }


def scenario(name: str, clean, runs: int, seed: int, noise_var: float, harmonic: int | None) -> dict:
    x, angle, speed, _, told = clean
    per_run = []
    for r in range(runs):
        y = x + math.sqrt(noise_var) * noise_rng(seed, "tachless", name, r).standard_normal(x.size)
        tracker, segments = track(y, told, harmonic)
        result = errors(segments, angle, speed)
        result.update(losses=tracker.counters["losses"], failed_searches=tracker.counters["failed_searches"],
                      harmonic=tracker.harmonic_followed, snr=tracker.last_snr)
        per_run.append(result)
    return summarise(per_run)


def summarise(per_run: list[dict]) -> dict:
    locked = [r for r in per_run if r["locked"]]
    out = {"runs": len(per_run), "locked_runs": len(locked),
           "losses": sum(r["losses"] for r in per_run),
           "harmonics": sorted({r["harmonic"] for r in per_run if r["harmonic"] is not None}),
           "snr_median": float(np.median([r["snr"] for r in per_run if r["snr"] is not None]))}
    for key in ("rms_deg", "max_deg", "rms_samples", "max_samples", "first_angle_s", "locked_fraction"):
        values = np.array([r[key] for r in locked])
        if values.size:
            out[key] = {"median": float(np.median(values)), "min": float(values.min()), "max": float(values.max())}
    return out


def measure(runs: int = 10, seed: int = 0, progress=lambda text: None) -> dict:
    scenarios = {"steady 22 Hz": ("steady", 0.0, 1.0), "run-up 10-22 Hz in 8 s": ("runup", 0.0, 1.0)}
    scenarios.update({f"fluctuation {a:.0%} at {f:g} Hz": ("steady", a, f) for a, f in FLUCTUATIONS})
    results: dict = {"runs": runs, "seed": seed, "noise_var": PAPER_NOISE_VAR, "scenarios": {}, "noise": {}}
    for name, (kind, a, f) in scenarios.items():
        clean = simulate(kind, a, f)
        results["scenarios"][name] = {
            label: scenario(name, clean, runs, seed, PAPER_NOISE_VAR, harmonic)
            for label, harmonic in (("strongest harmonic", None), ("first harmonic", 1))
        }
        progress(name)
    clean = simulate("steady")
    for noise_var in NOISE_VARS:
        results["noise"][f"{noise_var:g}"] = {
            label: scenario(f"noise {noise_var:g}", clean, runs, seed, noise_var, harmonic)
            for label, harmonic in (("strongest harmonic", None), ("first harmonic", 1))
        }
        progress(f"noise variance {noise_var:g}")
    return results


def table(results: dict) -> str:
    """The results as a markdown table (median [min, max] over the runs)."""

    def cell(entry: dict, key: str, digits: int = 3) -> str:
        if key not in entry:
            return "-"
        v = entry[key]
        return f"{v['median']:.{digits}f} [{v['min']:.{digits}f}, {v['max']:.{digits}f}]"

    rows = ["| scenario | harmonic | locked runs | RMS error, deg | max error, deg | RMS error, samples | "
            "max error, samples | first angle, s | lost locks |", "|---|---|---|---|---|---|---|---|---|"]
    groups = [(n, e) for n, e in results["scenarios"].items()]
    groups += [(f"steady, noise variance {v}", e) for v, e in results["noise"].items()]
    for name, entries in groups:
        for label, e in entries.items():
            followed = ",".join(map(str, e["harmonics"])) or "-"
            rows.append(f"| {name} | {label} ({followed}) | {e['locked_runs']}/{e['runs']} | {cell(e, 'rms_deg')} | "
                        f"{cell(e, 'max_deg')} | {cell(e, 'rms_samples', 2)} | {cell(e, 'max_samples', 2)} | "
                        f"{cell(e, 'first_angle_s', 2)} | {e['losses']} |")
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m study.tachless", description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=10, help="noise realisations per scenario (default 10)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default=None, metavar="FILE.json", help="also write the results as JSON")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    results = measure(args.runs, args.seed, lambda text: print(f"  {text} ({time.perf_counter() - started:.0f} s)",
                                                              file=sys.stderr, flush=True))
    print(table(results))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
