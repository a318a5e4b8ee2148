"""Shaft-synchronous signals: angle-domain resampling from the tach, the time-synchronous average and
the regular, residual and difference signals the gear indicators are computed from.

Angle-domain resampling ("computed order tracking", Fyfe and Munck 1997, Mech. Syst. Signal Process.
11(2)): the tach gives the sample index at which each pinion revolution starts. The sample position of
shaft angle ``phi`` (in revolutions) is interpolated from the pulses by the quadratic through the three
pulses nearest the revolution (linear when only two are known), which holds under a steadily changing
speed. Each revolution is resampled to ``points`` equally spaced angles by interpolating the samples, so
that revolutions of different durations line up angle by angle and can be averaged.

Time-synchronous average (TSA; Braun 1975, McFadden 1987): the mean of the angle-domain revolutions.
Components not synchronous with the pinion (noise, other shafts) average out as 1/sqrt(R).

Signals derived from the TSA (definitions of Lebold, McClintic, Campbell, Byington and Maynard 2000,
"Review of vibration analysis methods for gearbox diagnostics and prognostics", Proc. 54th MFPT), for
a pinion of ``teeth`` teeth so that the mesh is at shaft orders ``m * teeth``:

- regular signal: the mesh harmonics only (orders m * teeth, m >= 1);
- residual signal: the TSA without its mean, the mesh harmonics and the low shaft orders
  1..``shaft_orders`` (the "shaft frequency and harmonics");
- difference signal: the residual signal without the first ``sidebands`` sideband orders
  m * teeth +- k around each mesh harmonic as well.

>>> import numpy as np

from schemas.geometry import PAPER_POINTS_PER_REVOLUTION
>>> phi = np.arange(1400) / 1400
>>> s = decompose(np.cos(2 * np.pi * 14 * phi) + 0.1 * np.cos(2 * np.pi * 5 * phi), teeth=14)
>>> round(float(np.abs(s.regular - np.cos(2 * np.pi * 14 * phi)).max()), 12)
0.0
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from schemas.geometry import PAPER_POINTS_PER_REVOLUTION


def _revolution_positions(pulses: np.ndarray, revolutions: np.ndarray, points: int) -> np.ndarray:
    """Sample positions of ``points`` equal angles from the start of each of ``revolutions``.

    Revolutions are numbered from the first pulse (revolution j starts at ``pulses[j]``); the position
    is the quadratic through the three pulses around the revolution (Fyfe and Munck 1997), or the line
    through two. Outside the pulses the nearest polynomial is extended. One row per revolution.
    """
    m = len(pulses) - 1
    phi = revolutions[:, None] + np.arange(points) / points
    p = pulses.astype(np.float64)
    if m == 1:
        return p[0] + phi * (p[1] - p[0])
    s = np.clip(revolutions - 1, 0, m - 2)
    f0, f1, f2 = p[s][:, None], p[s + 1][:, None], p[s + 2][:, None]
    u = phi - s[:, None]  # Newton form of the quadratic through (s, f0), (s + 1, f1), (s + 2, f2)
    return f0 + u * (f1 - f0) + u * (u - 1) * 0.5 * (f2 - 2 * f1 + f0)


def angle_resample(
    samples: np.ndarray,
    start_sample: int,
    pulses: np.ndarray,
    points: int = PAPER_POINTS_PER_REVOLUTION,
) -> np.ndarray:
    """Resample the whole revolutions of ``samples`` to ``points`` equal angles each.

    ``samples[i]`` is sample number ``start_sample + i``; ``pulses`` are the absolute sample indices
    at which revolutions start (they may lie before the samples, to steady the speed estimate). The
    result has one row per revolution that lies wholly inside the samples (all its angle positions
    between the first and the last sample), in order. A revolution before the first pulse or after the
    last one is included when it fits, its speed extrapolated from the nearest pulses. Fewer than two
    pulses give no revolutions (shape ``(0, points)``).

    Positions between samples are interpolated linearly; at constant speed, with a revolution a whole
    multiple of ``points`` samples, the positions fall on samples and the resampling is exact.
    """
    return resample_revolutions(samples, start_sample, pulses, points)[0]


def resample_revolutions(
    samples: np.ndarray,
    start_sample: int,
    pulses: np.ndarray,
    points: int = PAPER_POINTS_PER_REVOLUTION,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`angle_resample`, and the absolute sample position at which each revolution starts."""
    x = np.asarray(samples, dtype=np.float64)
    if points < 2:
        raise ValueError(f"points must be >= 2, got {points!r}")
    p = np.unique(np.asarray(pulses, dtype=np.int64))
    none = np.zeros((0, points)), np.zeros(0)
    if len(p) < 2 or np.any(np.diff(p) < 2):
        return none
    first_rev = -int(np.ceil(max(p[0] - start_sample, 0) / (p[1] - p[0])))
    last_rev = len(p) - 1 + int(np.ceil(max(start_sample + len(x) - p[-1], 0) / (p[-1] - p[-2])))
    positions = _revolution_positions(p, np.arange(first_rev, last_rev + 1), points) - start_sample
    fits = (
        (positions[:, 0] >= -1e-9)
        & (positions[:, -1] <= len(x) - 1 + 1e-9)
        & np.all(np.diff(positions, axis=1) > 0, axis=1)
    )
    positions = positions[fits]
    if len(positions) == 0:
        return none
    rows = np.interp(positions.ravel(), np.arange(len(x), dtype=np.float64), x).reshape(positions.shape)
    return rows, positions[:, 0] + start_sample


def synchronous_average(revolutions: np.ndarray) -> np.ndarray:
    """Time-synchronous average: the mean over the rows (revolutions) of an angle-domain array."""
    r = np.asarray(revolutions, dtype=np.float64)
    if r.ndim != 2 or r.shape[0] == 0:
        raise ValueError(f"revolutions must be a non-empty (R, points) array, got shape {r.shape}")
    return r.mean(axis=0)


def order_amplitudes(tsa: np.ndarray) -> np.ndarray:
    """Single-sided amplitude of each shaft order 0..N//2 of a one-revolution signal of N points."""
    return _amplitudes(np.fft.rfft(tsa), len(tsa))


def _amplitudes(spectrum: np.ndarray, n: int) -> np.ndarray:
    a = np.abs(spectrum) * (2.0 / n)
    a[0] *= 0.5  # DC and the Nyquist order are not folded
    if n % 2 == 0:
        a[-1] *= 0.5
    return a


@dataclass(frozen=True, eq=False)
class SynchronousSignals:
    """A TSA and the signals derived from it (see the module docstring); all of length ``points``."""

    tsa: np.ndarray
    regular: np.ndarray
    residual: np.ndarray
    difference: np.ndarray
    amplitudes: np.ndarray  # order_amplitudes(tsa)
    teeth: int

    @property
    def mesh_orders(self) -> np.ndarray:
        """The mesh harmonic orders m * teeth (m >= 1) resolved by the angle sampling."""
        return np.arange(self.teeth, len(self.amplitudes), self.teeth)


@lru_cache(maxsize=32)
def _order_masks(n: int, teeth: int, shaft_orders: int, sidebands: int) -> np.ndarray:
    """Rows: which rfft orders the regular, residual and difference signals keep (read-only)."""
    orders = np.arange(n // 2 + 1)
    mesh = (orders % teeth == 0) & (orders > 0)
    offset = np.minimum(orders % teeth, teeth - orders % teeth)  # distance to the nearest mesh order
    near_mesh = (offset >= 1) & (offset <= sidebands) & (orders >= teeth - sidebands)
    low_shaft = (orders >= 1) & (orders <= shaft_orders)
    residual = ~(mesh | low_shaft) & (orders > 0)
    masks = np.array([mesh, residual, residual & ~near_mesh], dtype=np.float64)
    masks.flags.writeable = False
    return masks


def decompose(
    tsa: np.ndarray, teeth: int, shaft_orders: int = 1, sidebands: int = 1
) -> SynchronousSignals:
    """Split a one-revolution TSA into regular, residual and difference signals (Lebold et al. 2000)."""
    x = np.asarray(tsa, dtype=np.float64)
    n = len(x)
    if teeth < 1 or teeth > n // 2:
        raise ValueError(f"teeth must be in 1..{n // 2} for a TSA of {n} points, got {teeth!r}")
    if shaft_orders < 0:
        raise ValueError(f"shaft_orders must be >= 0, got {shaft_orders!r}")
    if not 0 <= sidebands < teeth / 2:
        raise ValueError(f"sidebands must be in 0..{(teeth - 1) // 2} for {teeth} teeth, got {sidebands!r}")
    spectrum = np.fft.rfft(x)
    regular, residual, difference = np.fft.irfft(spectrum * _order_masks(n, teeth, shaft_orders, sidebands), n)
    return SynchronousSignals(x, regular, residual, difference, _amplitudes(spectrum, n), int(teeth))
