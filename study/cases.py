"""The four cases of the paper as signals: a clean response simulated once, noise added per seed.

At constant speed the clean response is deterministic, so each case is simulated once with the model
(`gearmodel.gearbox.Gearbox`) and every Monte Carlo run adds its own independent Gaussian noise of
variance sigma^2 (Eq 8). Each (role, case, run) triple has its own random stream derived from the study
seed, so results do not depend on the order in which runs are computed.
"""

from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass

import numpy as np

from study.paper import CASES, WINDOW_SIZE

# Independent random streams: one per purpose, so that design and test data never share noise.
ROLES = {"design": 0, "test": 1, "arl": 2, "snr": 3, "beyond_design": 4, "beyond_test": 5, "runup": 6, "monitor_check": 7,
         "false_alarms": 8, "tachless": 9}


def noise_rng(seed: int, role: str, case: str, run: int) -> np.random.Generator:
    """The random stream of one realisation: independent across roles, cases and runs."""
    case_id = list(CASES).index(case) if case in CASES else 100 + zlib.crc32(case.encode())
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(ROLES[role], case_id, run)))


@dataclass(frozen=True)
class CleanCase:
    """One case's clean response over a whole number of windows."""

    name: str
    crack: float
    fs: float
    shaft_hz: float
    signal: np.ndarray  # (n,) clean measured channel, m/s^2
    mesh_stiffness: np.ndarray  # (n,) k_e(t), N/m
    tach_indices: np.ndarray  # sample indices of the revolution starts

    @property
    def window_seconds(self) -> float:
        return WINDOW_SIZE / self.fs

    @property
    def periodic(self) -> bool:
        """Whether every simulated window is the same (constant speed, steady state), to 1e-6 relative."""
        w = self.signal[: self.signal.size // WINDOW_SIZE * WINDOW_SIZE].reshape(-1, WINDOW_SIZE)
        return bool(np.max(np.abs(w - w[0])) <= 1e-6 * max(np.max(np.abs(w[0])), 1e-300))

    def windows(self, n_windows: int) -> np.ndarray:
        """The first n_windows clean windows as an (n_windows, WINDOW_SIZE) array.

        Beyond the simulated length the steady-state window repeats, which is exact when the
        response is periodic with the window (checked; a ValueError otherwise).
        """
        n = n_windows * WINDOW_SIZE
        if n <= self.signal.size:
            return self.signal[:n].reshape(n_windows, WINDOW_SIZE)
        if not self.periodic:
            raise ValueError(f"n_windows={n_windows} exceeds the {self.signal.size // WINDOW_SIZE} simulated "
                             "and the response is not periodic with the window")
        return np.broadcast_to(self.signal[:WINDOW_SIZE], (n_windows, WINDOW_SIZE))

    def noisy_windows(self, n_windows: int, noise_var: float, rng: np.random.Generator) -> np.ndarray:
        """Clean windows plus independent Gaussian noise of variance noise_var (Eq 8)."""
        clean = self.windows(n_windows)
        return clean + np.sqrt(noise_var) * rng.standard_normal(clean.shape)


@functools.lru_cache(maxsize=16)
def simulate_case(name: str, crack: float, n_windows: int, params=None) -> CleanCase:
    """Simulate the clean response of one case for n_windows windows with the model.

    Deterministic, so it is simulated once per process (the arrays are read-only).
    """
    from gearmodel.gearbox import Gearbox
    from gearmodel.parameters import GearParameters

    gb = Gearbox(params if params is not None else GearParameters(), crack=crack, seed=0)
    block = gb.generate(n_windows * WINDOW_SIZE)
    return CleanCase(
        name=name,
        crack=crack,
        fs=float(gb.fs),
        shaft_hz=float(gb.shaft_hz),
        signal=read_only(block.clean),
        mesh_stiffness=read_only(block.mesh_stiffness),
        tach_indices=read_only(block.tach_indices, np.int64),
    )


def read_only(x, dtype=np.float64) -> np.ndarray:
    a = np.array(x, dtype=dtype)
    a.setflags(write=False)
    return a


def simulate_cases(n_windows: int, cases: dict[str, float] = CASES, params=None) -> dict[str, CleanCase]:
    return {name: simulate_case(name, crack, n_windows, params) for name, crack in cases.items()}
