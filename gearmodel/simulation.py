"""Batch simulation: a loop over the streaming Gearbox (or the stationary periodic fast path)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gearmodel.gearbox import Gearbox, Schedule
from gearmodel.matrices import DOFS, GearSystem, build_system, dof_index
from gearmodel.measurement import AntiAliasFilter, MeasurementChain, Tachometer, make_noise
from gearmodel.parameters import GearParameters
from gearmodel.periodic import PeriodicResponse
from schemas.geometry import PAPER_SAMPLE_RATE

METHODS = ("newmark", "periodic")


@dataclass(frozen=True)
class Simulation:
    """A simulated record; the system is M q'' + C q' + (K0 + k_e V V^T) q = F, state q0, v0 at t[0]."""

    t: np.ndarray
    fs: float
    channel: str
    signal: np.ndarray
    clean: np.ndarray
    acceleration: np.ndarray
    mesh_stiffness: np.ndarray
    tach_indices: np.ndarray
    system: GearSystem
    F: np.ndarray
    q0: np.ndarray
    v0: np.ndarray
    dofs: tuple[str, ...] = DOFS


def sample_count(duration: float, fs: float) -> int:
    """Samples in ``duration`` seconds (rounded); ValueError unless at least one."""
    if not (isinstance(duration, (int, float)) and duration > 0 and np.isfinite(duration)):
        raise ValueError(f"duration must be a number of seconds > 0, got {duration!r}")
    return max(1, int(round(duration * fs)))


def simulate(
    params: GearParameters | None = None,
    crack: float = 0.0,
    duration: float = 84000 / PAPER_SAMPLE_RATE,  # the paper's 84 000 samples
    noise_var: float | None = None,
    seed: int = 0,
    dof: str = "y1",
    speed: float | Schedule | None = None,
    torque: float | Schedule | None = None,
    method: str = "newmark",
    block: int = 8192,
    crack_profile: str = "step",
    speed_fluctuation: float = 0.0,
    fluctuation_hz: float = 1.0,
    chain: MeasurementChain | None = None,
) -> Simulation:
    """Simulate ``duration`` seconds after the discarded start-up.

    ``method="newmark"`` generates the stream block by block with Gearbox; ``"periodic"`` tiles the
    periodic steady state (stationary only: no speed fluctuation) and adds the same noise stream.
    The realism options are Gearbox's.
    """
    params = GearParameters() if params is None else params
    n = sample_count(duration, params.fs)
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if method == "periodic":
        if speed is not None or torque is not None or speed_fluctuation:
            raise ValueError("method 'periodic' is for the stationary case: give neither speed, torque nor speed fluctuation")
        return _simulate_periodic(params, crack, n, noise_var, seed, dof, crack_profile,
                                  MeasurementChain() if chain is None else chain)
    if not block > 0:
        raise ValueError(f"block must be > 0, got {block!r}")
    gb = Gearbox(params, crack=crack, noise_var=noise_var, seed=seed, dof=dof, speed=speed, torque=torque,
                 crack_profile=crack_profile, speed_fluctuation=speed_fluctuation, fluctuation_hz=fluctuation_hz,
                 chain=chain)
    blocks = [gb.generate(1)]
    q0, v0 = gb.q, gb.v
    while sum(len(b.t) for b in blocks) < n:
        blocks.append(gb.generate(min(block, n - sum(len(b.t) for b in blocks))))
    force = gb.torque0 * gb.system.F_unit
    return Simulation(
        t=np.concatenate([b.t for b in blocks]),
        fs=gb.fs,
        channel=dof,
        signal=np.concatenate([b.signal for b in blocks]),
        clean=np.concatenate([b.clean for b in blocks]),
        acceleration=np.concatenate([b.acceleration for b in blocks]),
        mesh_stiffness=np.concatenate([b.mesh_stiffness for b in blocks]),
        tach_indices=np.concatenate([b.tach_indices for b in blocks]),
        system=gb.system,
        F=force,
        q0=q0,
        v0=v0,
    )


def _simulate_periodic(
    params: GearParameters, crack: float, n: int, noise_var: float | None, seed: int, dof: str,
    crack_profile: str, chain: MeasurementChain,
) -> Simulation:
    channel = dof_index(dof)
    chain.check(params.fs, params.samples_per_rev)
    r = chain.model_steps
    model = params if r == 1 else params.model_copy(update={"fs": params.fs * r})
    response = PeriodicResponse(model, crack, crack_profile)
    spr = response.samples_per_rev // r
    if r == 1:
        acc = response.samples(0, n)
        clean = acc[:, channel].copy()
        stiffness = response.mesh_stiffness[np.arange(n) % spr]
    else:  # one revolution at the model's step, filtered in its periodic steady state, every r-th kept
        rev_acc = response.acceleration[::r]
        measured = AntiAliasFilter(chain.antialias_hz, chain.antialias_order, model.fs).steady(response.acceleration[:, channel])[::r]
        reps = -(-n // spr)
        acc = np.tile(rev_acc, (reps, 1))[:n]
        clean = np.tile(measured, reps)[:n]
        stiffness = np.tile(response.mesh_stiffness[::r], reps)[:n]
    noise = make_noise(noise_var, seed, chain, params.fs)
    signal = clean if noise is None else clean + noise.draw(n)
    if chain.tach_offset == 0.0 and chain.tach_jitter == 0.0:
        tach = np.arange(0, n, spr, dtype=np.int64)
    else:
        tacho = Tachometer(chain.tach_offset, chain.tach_jitter, 1, seed, -1.0 / spr)
        i = np.arange(n, dtype=np.int64)
        tach = tacho.pulses(i, i / spr, n)
    ndof = len(DOFS)
    return Simulation(
        t=np.arange(n) / params.fs,
        fs=params.fs,
        channel=dof,
        signal=signal,
        clean=clean,
        acceleration=acc,
        mesh_stiffness=stiffness,
        tach_indices=tach,
        system=build_system(params),
        F=params.motor_torque * response.system.F_unit,
        q0=response.first_state[:ndof].copy(),
        v0=response.first_state[ndof : 2 * ndof].copy(),
    )
