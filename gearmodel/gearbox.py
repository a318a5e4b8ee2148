"""The simulated gearbox: a stream source that produces the sensor signals block by block.

The state is the vibration about the nominal rotation. It starts from static equilibrium under
the load, ``params.transient_s`` seconds before t = 0, and that start-up transient is simulated
and discarded at construction. Every block then continues the same Newmark stepper.

Speed and torque may be functions of time t (s, vectorised over numpy arrays): the mesh stiffness
and the crack follow the pinion *angle*, the integral of the speed (trapezoidal rule, carried
from sample to sample), and a tach pulse marks the first sample of each pinion revolution.
During the discarded start-up the speed and torque are held at their values at t = 0.
``torque`` is the load (as a motor torque, the receiver's balancing it); when the speed changes,
the motor also supplies the torque that accelerates the nominal rotation, and every inertia feels
its share of that acceleration (GearSystem.inertial_load; docs/model.md).

Realism beyond the paper (all off by default, when the stream is the paper's to the bit):
``crack_profile="smooth"`` (the potential-energy crack, gearmodel.crack_stiffness),
``speed_fluctuation`` (a fraction) at ``fluctuation_hz`` (the speed times 1 + a sin(2 pi f t), on
top of any speed schedule), and a ``chain`` (gearmodel.measurement.MeasurementChain: anti-alias
filter on a finer model step, tach offset and jitter, noise colour).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from gearmodel.matrices import DOFS, GearSystem, build_system, dof_index
from gearmodel.measurement import AntiAliasFilter, MeasurementChain, Tachometer, make_noise
from gearmodel.mesh_stiffness import CRACK_PROFILES, mesh_stiffness
from gearmodel.newmark import NewmarkStepper
from gearmodel.parameters import GearParameters

Schedule = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SignalBlock:
    """n consecutive samples of the simulated sensor."""

    start_index: int  # sample index of signal[0]; 0 is the first sample after the start-up
    t: np.ndarray  # (n,) s, start_index / fs onwards
    signal: np.ndarray  # (n,) measured channel, m/s^2 (rad/s^2 for a rotation), noisy if noise is set
    clean: np.ndarray  # (n,) the same channel without noise (after the chain's anti-alias filter, if any)
    acceleration: np.ndarray  # (n, 10) all DOFs in DOFS order, at the sample instants, unfiltered
    mesh_stiffness: np.ndarray  # (n,) k_e used at each sample, N/m
    tach_indices: np.ndarray  # (k,) int64 absolute indices of the first sample of each pinion revolution


def _schedule(value: float | Schedule | None, default: float, name: str) -> tuple[float, Schedule | None]:
    """(value at t = 0, callable or None when constant)."""
    if value is None:
        return default, None
    if callable(value):
        v0 = float(np.asarray(value(np.zeros(1)), dtype=np.float64).reshape(-1)[0])
        if not math.isfinite(v0):
            raise ValueError(f"{name}(0) must be finite, got {v0!r}")
        return v0, value
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return v, None


def _evaluate(schedule: Schedule, t: np.ndarray, name: str) -> np.ndarray:
    values = np.asarray(schedule(t), dtype=np.float64)
    values = np.broadcast_to(values, t.shape) if values.ndim == 0 else values.reshape(t.shape)
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{name}(t) returned a non-finite value")
    return values


def _fluctuating(base: Schedule | None, speed0: float, amplitude: float, hz: float) -> Schedule:
    """The speed (schedule, or constant speed0) times 1 + amplitude sin(2 pi hz t)."""

    def speed(t: np.ndarray) -> np.ndarray:
        nominal = speed0 if base is None else _evaluate(base, t, "speed")
        return nominal * (1.0 + amplitude * np.sin(2.0 * np.pi * hz * t))

    return speed


class Gearbox:
    """Streaming source of gearbox vibration; see the module docstring."""

    def __init__(
        self,
        params: GearParameters | None = None,
        crack: float = 0.0,
        noise_var: float | None = None,
        seed: int = 0,
        dof: str = "y1",
        speed: float | Schedule | None = None,
        torque: float | Schedule | None = None,
        crack_profile: str = "step",
        speed_fluctuation: float = 0.0,
        fluctuation_hz: float = 1.0,
        chain: MeasurementChain | None = None,
    ) -> None:
        self.params = params = GearParameters() if params is None else params
        self.crack = crack
        if crack_profile not in CRACK_PROFILES:
            raise ValueError(f"crack profile must be one of {', '.join(CRACK_PROFILES)}, got {crack_profile!r}")
        self.crack_profile = crack_profile
        self.dof = dof
        self._channel = dof_index(dof)
        self.noise_var = noise_var
        self.seed = seed
        self.fs = float(params.fs)
        self.shaft_hz, self._speed = _schedule(speed, params.shaft_hz, "speed")
        self.torque0, self._torque = _schedule(torque, params.motor_torque, "torque")
        if not (math.isfinite(speed_fluctuation) and 0.0 <= speed_fluctuation < 1.0):
            raise ValueError(f"speed fluctuation must be a fraction in [0, 1), got {speed_fluctuation!r}")
        if not (math.isfinite(fluctuation_hz) and fluctuation_hz > 0.0):
            raise ValueError(f"fluctuation frequency must be > 0 Hz, got {fluctuation_hz!r}")
        self.speed_fluctuation, self.fluctuation_hz = float(speed_fluctuation), float(fluctuation_hz)
        if speed_fluctuation > 0.0:
            self._speed = _fluctuating(self._speed, self.shaft_hz, speed_fluctuation, fluctuation_hz)
        self.chain = chain = MeasurementChain() if chain is None else chain
        chain.check(self.fs, self.fs / self.shaft_hz)
        self._noise = make_noise(noise_var, seed, chain, self.fs)
        self._steps = chain.model_steps  # model steps per sample
        self._model_fs = self.fs * self._steps
        self.dt = 1.0 / self._model_fs  # the model's step
        self.system: GearSystem = build_system(params)
        self._filter = None if chain.antialias_hz is None else AntiAliasFilter(chain.antialias_hz, chain.antialias_order, self._model_fs)

        n_start = int(round(params.transient_s * self.fs)) * self._steps
        first = -n_start - 1  # the static-equilibrium state is the state at this model step
        u_first = self._stationary_positions(np.array([first]))[0]
        k_first = float(mesh_stiffness(np.array([u_first]), params, self.crack, profile=crack_profile)[0])
        q_static = np.linalg.lstsq(self.system.stiffness(k_first), self.torque0 * self.system.F_unit, rcond=None)[0]
        # Measure rotations from the nominal rotation: no mass-weighted rigid-body component.
        phi, M = self.system.rigid_body_mode, self.system.M
        q_static -= phi * (phi @ M @ q_static) / (phi @ M @ phi)
        self.stepper = NewmarkStepper(
            self.system.M, self.system.C, self.system.K0, self.system.V,
            np.stack([self.system.F_unit, self.system.inertial_load]), self.dt,
            q0=q_static, v0=np.zeros(len(DOFS)), k0=k_first, load0=[self.torque0, 0.0], t0=first * self.dt,
        )  # fmt: skip
        self._next = first + 1
        self._last_position = u_first  # mesh position of the state's sample, carried for the speed integral
        self._last_revolution = math.floor(first * self.shaft_hz / self._model_fs)  # whole revolutions there
        self._tach = None
        if not (chain.model_steps == 1 and chain.tach_offset == 0.0 and chain.tach_jitter == 0.0):
            self._tach = Tachometer(chain.tach_offset, chain.tach_jitter, self._steps, seed,
                                    first * self.shaft_hz / self._model_fs)
        self._last_speed = self.shaft_hz
        self._crack_before = self._crack  # the crack in effect at the state's sample
        self._run(n_start)  # the start-up transient, discarded (it also settles the anti-alias filter)
        self.n_samples = 0  # samples generated since t = 0

    @property
    def crack(self) -> float:
        return self._crack

    @crack.setter
    def crack(self, value: float) -> None:
        if not (isinstance(value, (int, float)) and 0.0 <= value < 1.0):
            raise ValueError(f"crack must be a fraction in [0, 1), got {value!r}")
        self._crack = float(value)

    @property
    def next_index(self) -> int:
        return self._next // self._steps

    @property
    def q(self) -> np.ndarray:
        """Displacements at the last generated sample."""
        return self.stepper.q

    @property
    def v(self) -> np.ndarray:
        return self.stepper.v

    def _stationary_positions(self, index: np.ndarray) -> np.ndarray:
        # u = i * f_m / fs from the integer index: no drift. With a whole number P of samples per
        # revolution, i is first reduced modulo P, so every revolution sees the same k_e values.
        spr = self._model_fs / self.shaft_hz
        if spr == round(spr):
            index = index % int(round(spr))
        return index * (self.params.z1 * self.shaft_hz) / self._model_fs

    def _positions(self, index: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Mesh positions u and the nominal pinion acceleration (rad/s^2) at the samples."""
        if self._speed is None or index[0] < 0:
            return self._stationary_positions(index), np.zeros(len(index))
        speed = _evaluate(self._speed, t, "speed")
        prev = np.concatenate([[self._last_speed], speed[:-1]])
        steps = (0.5 * self.params.z1 / self._model_fs) * (prev + speed)
        u = np.cumsum(np.concatenate([[self._last_position], steps]))[1:]
        self._last_speed = float(speed[-1])
        return u, (2.0 * np.pi * self._model_fs) * (speed - prev)

    def _run(self, n: int) -> tuple[np.ndarray, ...]:
        """n model steps: (model indices, t, k_e, accelerations (n, 10), tach pulses (sample indices),
        the measured channel after the anti-alias filter)."""
        index = self._next + np.arange(n, dtype=np.int64)
        if n == 0:
            empty = np.zeros(0)
            return index, empty, empty, np.zeros((0, len(DOFS))), index, empty
        t = index / self._model_fs
        u, angular_acceleration = self._positions(index, t)
        profile = self.crack_profile
        k = mesh_stiffness(u, self.params, self._crack, profile=profile)
        # Just before each sample: differs at the crack's edges, and where the crack was set.
        k_before = mesh_stiffness(u, self.params, self._crack, side="left", profile=profile)
        if self._crack != self._crack_before:
            k_before[0] = mesh_stiffness(u[:1], self.params, self._crack_before, side="left", profile=profile)[0]
        if self._torque is None or index[0] < 0:
            torque = np.full(n, self.torque0)
        else:
            torque = _evaluate(self._torque, t, "torque")
        acc = self.stepper.advance(k, np.column_stack([torque, angular_acceleration]), k_before=k_before)
        self._crack_before = self._crack
        if self._speed is None or index[0] < 0:
            revolutions = index * self.shaft_hz / self._model_fs  # unreduced: exact at whole revolutions
        else:
            revolutions = u / self.params.z1
        if self._tach is None:
            # The speed integral is a float sum: a revolution that ends exactly on a sample may come out
            # a hair short of the whole number, and its pulse a sample late. 1e-9 rev is far below a sample.
            whole = np.floor(revolutions + 1e-9)
            tach = index[np.diff(np.concatenate([[self._last_revolution], whole])) > 0]
            self._last_revolution = float(whole[-1])
        else:
            tach = self._tach.pulses(index, revolutions, (self._next + n) // self._steps)
        measured = acc[:, self._channel] if self._filter is None else self._filter.apply(acc[:, self._channel])
        self._last_position = float(u[-1])
        self._next += n
        return index, t, k, acc, tach, measured

    def generate(self, n: int) -> SignalBlock:
        """The next n samples (n >= 0); the state carries over to the next call."""
        if not isinstance(n, (int, np.integer)) or n < 0:
            raise ValueError(f"n must be an integer >= 0, got {n!r}")
        r = self._steps
        index, t, k, acc, tach, measured = self._run(int(n) * r)
        if r > 1:  # the converter keeps every r-th model value: sample i is model step r i
            index, k, acc, measured = index[::r] // r, k[::r], acc[::r], measured[::r]
            t = index / self.fs
        clean = measured.copy()
        signal = clean if self._noise is None else clean + self._noise.draw(int(n))
        self.n_samples += int(n)
        return SignalBlock(
            start_index=int(index[0]) if n else self.next_index,  # an empty block starts where the next will
            t=t,
            signal=signal,
            clean=clean,
            acceleration=acc,
            mesh_stiffness=k,
            tach_indices=tach.astype(np.int64),
        )
