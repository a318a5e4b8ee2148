"""Simulate the gearbox at constant speed and write the signals to an .npz file.

The start-up transient is simulated from static equilibrium and discarded; t starts at 0 after it.
The file holds exactly: t (N,), fs (), mesh_stiffness (N,) the k_e(t) used, acceleration (N, 10)
all DOFs, dofs (10,) their names, channel () the measured DOF, signal (N,) the measured channel
(noisy when --noise-var is given), tach_indices (k,) the samples of the tach pulses, and the system integrated, M q'' + C q' + (K0 + k_e(t) V V^T) q = F:
M, C, K0 (10, 10), V, F (10,), with the state q0, v0 (10,) at t[0]. Between samples k_e is linear,
except at a crack's edges, where it jumps and the sample holds the value from that instant on.

The realism flags (--crack-profile, --antialias, --speed-fluctuation, --tach-offset, --tach-jitter,
--noise-colour; docs/model.md) change the stream; none given, it is the paper's. With them the
file's tach_indices are the pulses as the tach gave them and signal/acceleration are as sampled.

A one-paragraph summary goes to stdout: duration, samples, mean window STD (2800-sample windows)
and the strongest mesh harmonics.
"""

from __future__ import annotations

import argparse
import math
import os

from schemas.geometry import PAPER_WINDOW
from services.errors import UsageError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--crack", type=float, required=True, help="fractional mesh-stiffness reduction of the cracked tooth, in [0, 1)")
    parser.add_argument("--duration", type=float, required=True, help="seconds of signal after the discarded start-up (> 0)")
    parser.add_argument("--noise-var", type=float, default=None, help="variance of the added Gaussian noise, (m/s^2)^2 (default: no noise)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the noise generator (default 0)")
    parser.add_argument("--dof", default="y1", help="measured DOF: x1 y1 z1 theta_m theta_1 x2 y2 z2 theta_2 theta_r (default y1)")
    parser.add_argument(
        "--method", choices=("newmark", "periodic"), default="newmark",
        help="newmark: time stepping (default); periodic: the stationary periodic solution, repeated",
    )  # fmt: skip
    parser.add_argument("--out", required=True, help="output .npz file")
    from services.settings import add_realism_arguments

    add_realism_arguments(parser)


def _check(args: argparse.Namespace):
    from gearmodel.matrices import DOFS

    if not (math.isfinite(args.crack) and 0.0 <= args.crack < 1.0):
        raise UsageError(f"--crack must be a fraction in [0, 1), got {args.crack}")
    if not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be > 0 seconds, got {args.duration}")
    if args.noise_var is not None and not (math.isfinite(args.noise_var) and args.noise_var >= 0):
        raise UsageError(f"--noise-var must be >= 0, got {args.noise_var}")
    if args.dof not in DOFS:
        raise UsageError(f"--dof must be one of {', '.join(DOFS)}, got {args.dof!r}")
    from services.settings import realism_from_args

    realism = realism_from_args(args)
    if args.method == "periodic" and realism.speed_fluctuation:
        raise UsageError("--method periodic is for constant speed: it cannot take --speed-fluctuation")
    try:
        realism.check_crack(args.crack)
    except ValueError as exc:
        raise UsageError(f"--crack {args.crack}: {exc}") from None
    parent = os.path.dirname(os.path.abspath(args.out))
    if os.path.isdir(args.out) or not os.path.isdir(parent) or not os.access(parent, os.W_OK):
        raise UsageError(f"--out {args.out!r} is not a writable file path")
    return realism


def summary(sim, duration: float) -> str:
    """One paragraph: duration, samples, window STD and the strongest mesh harmonics."""
    import numpy as np

    from gearmodel.matrices import DOF_UNITS, dof_index
    from gearmodel.parameters import GearParameters

    unit = f"{DOF_UNITS[dof_index(sim.channel)]}/s^2"
    x = sim.signal
    n_win = len(x) // PAPER_WINDOW
    stds = [float(np.std(x[i * PAPER_WINDOW : (i + 1) * PAPER_WINDOW], ddof=1)) for i in range(n_win)]
    std_text = (
        f"mean window STD {np.mean(stds):.5f} (sd {np.std(stds, ddof=1) if n_win > 1 else 0.0:.5f}) over {n_win} windows of {PAPER_WINDOW} samples"
        if n_win
        else f"shorter than one {PAPER_WINDOW}-sample window"
    )
    f_m = GearParameters().mesh_hz
    spec = np.abs(np.fft.rfft(x)) * 2 / len(x)
    freqs = np.fft.rfftfreq(len(x), 1 / sim.fs)
    harmonics = []
    for h in range(1, int(sim.fs / 2 // f_m) + 1):
        i = int(np.argmin(np.abs(freqs - h * f_m)))
        harmonics.append((spec[i], h))
    top = sorted(harmonics, reverse=True)[:3]
    peaks = ", ".join(f"{h} f_m = {h * f_m:.0f} Hz ({a:.4g})" for a, h in top)
    return (
        f"Simulated {duration:g} s ({len(x)} samples at {sim.fs:g} Hz) of channel {sim.channel}: "
        f"{std_text} ({unit}); strongest mesh harmonics (amplitude, {unit}): {peaks}."
    )


def run(args: argparse.Namespace) -> int:
    realism = _check(args)
    import numpy as np

    from gearmodel.simulation import simulate

    sim = simulate(crack=args.crack, duration=args.duration, noise_var=args.noise_var, seed=args.seed, dof=args.dof,
                   method=args.method, **realism.gearbox_options())
    arrays = {
        "t": sim.t,
        "fs": np.array(sim.fs),
        "mesh_stiffness": sim.mesh_stiffness,
        "acceleration": sim.acceleration,
        "dofs": np.array(sim.dofs),
        "channel": np.array(sim.channel),
        "signal": sim.signal,
        "tach_indices": sim.tach_indices,
        "M": sim.system.M,
        "C": sim.system.C,
        "K0": sim.system.K0,
        "V": sim.system.V,
        "F": sim.F,
        "q0": sim.q0,
        "v0": sim.v0,
    }
    tmp = f"{args.out}.partial"
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, args.out)
    except OSError as exc:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise UsageError(f"cannot write --out {args.out!r}: {exc.strerror or exc}") from None
    print(summary(sim, args.duration))
    if realism.changed():
        print("Realism: " + ", ".join(f"{k} {v}" for k, v in realism.changed().items()) + ".")
    return 0
