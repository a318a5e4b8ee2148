"""Stationary fast path: the periodic steady-state response over one pinion revolution.

At constant speed and torque the excitation repeats every pinion revolution (z1 mesh periods,
the crack once), so after the start-up transient the Newmark response is periodic too. Its state
at the start of a revolution is the fixed point x* = Phi x* + psi of the one-revolution map,
where Phi (the monodromy, 30 x 30) and psi are found by running the *same* Newmark stepper over
one revolution from the unit states and from rest. The rigid-body rotation makes I - Phi
singular (a constant rotation is periodic too); the row phi^T M q = 0 picks the vibration about
the nominal rotation. One further revolution from x* gives the samples, which are then repeated.
"""

from __future__ import annotations

import numpy as np

from gearmodel.matrices import GearSystem, build_system
from gearmodel.mesh_stiffness import mesh_stiffness
from gearmodel.newmark import NewmarkStepper
from gearmodel.parameters import GearParameters


class PeriodicResponse:
    """The periodic response of the stationary gearbox (speed params.shaft_hz, torque params.motor_torque)."""

    def __init__(self, params: GearParameters | None = None, crack: float = 0.0, crack_profile: str = "step") -> None:
        self.params = params = GearParameters() if params is None else params
        spr = params.samples_per_rev
        if abs(spr - round(spr)) > 1e-9 * spr:
            raise ValueError(
                f"the periodic path needs a whole number of samples per revolution, fs/shaft_hz = {spr!r}"
            )
        self.samples_per_rev = n = int(round(spr))
        self.crack = crack
        self.fs = params.fs
        self.system: GearSystem = build_system(params)
        index = np.arange(n, dtype=np.int64)
        # The same mesh positions as Gearbox's stationary stream (u = i f_m / fs).
        u = index * params.mesh_hz / params.fs
        self.mesh_stiffness = mesh_stiffness(u, params, crack, profile=crack_profile)
        before = mesh_stiffness(u, params, crack, side="left", profile=crack_profile)  # differs at the crack's edges
        force = np.full(n, params.motor_torque)  # load factors: the force is motor_torque * F_unit
        sys = self.system
        ndof = len(sys.V)
        stepper = NewmarkStepper(sys.M, sys.C, sys.K0, sys.V, sys.F_unit, 1.0 / params.fs, np.zeros(ndof), np.zeros(ndof))

        def one_revolution(state: np.ndarray, forcing: np.ndarray) -> np.ndarray:
            stepper.set_state(state)
            stepper.advance(self.mesh_stiffness, forcing, k_before=before)
            return stepper.state()

        # Work in (q/dt^2, v/dt, a): all three in acceleration units, so that the solve is
        # equally accurate for displacements (1e-9 m) and accelerations (1 m/s^2).
        dt = 1.0 / params.fs
        scale = np.concatenate([np.full(ndof, dt * dt), np.full(ndof, dt), np.ones(ndof)])
        zero = np.zeros_like(force)
        phi = np.column_stack([one_revolution(scale * e, zero) / scale for e in np.eye(3 * ndof)])
        rigid = np.concatenate([sys.M @ sys.rigid_body_mode, np.zeros(2 * ndof)]) * scale
        lhs = np.vstack([np.eye(3 * ndof) - phi, rigid / np.linalg.norm(rigid)])
        y = np.zeros(3 * ndof)
        for _ in range(3):  # iterative refinement against the actual one-revolution map
            residual = one_revolution(scale * y, force) / scale - y
            y = y + np.linalg.lstsq(lhs, np.concatenate([residual, [-rigid @ y / np.linalg.norm(rigid)]]), rcond=None)[0]
        self.state = scale * y  # (q, v, a) at the last sample of a revolution, before sample 0
        stepper.set_state(self.state)
        self.acceleration, self.displacement = stepper.advance(self.mesh_stiffness, force, displacement=True, k_before=before)
        stepper.set_state(self.state)
        stepper.advance(self.mesh_stiffness[:1], force[:1], k_before=before[:1])
        self.first_state = stepper.state()  # (q, v, a) at sample 0 of every revolution
        # How periodic the result is: the revolution's end state against its start (relative, scaled).
        end = one_revolution(self.state, force) / scale
        self.closure = float(np.linalg.norm(end - y) / np.linalg.norm(y))

    def samples(self, start_index: int, n: int, dof: int | None = None) -> np.ndarray:
        """Samples start_index .. start_index + n - 1 of the periodic stream: accelerations (n, 10),
        or (n,) of one DOF (by index) when ``dof`` is given."""
        base = self.acceleration if dof is None else self.acceleration[:, dof]
        rolled = np.roll(base, -(start_index % self.samples_per_rev), axis=0)
        reps = -(-n // self.samples_per_rev)
        return np.tile(rolled, (reps,) + (1,) * (base.ndim - 1))[:n]
