"""Finding a gear mesh harmonic in a block of vibration: the acquisition search of the tachless
tracker (diagnostics.tachless), pure numpy.

The block's power spectrum (Hann window, zero-padded 4x) is searched for the first candidate
harmonic ``h`` of the mesh frequency that stands out, within its safe speed range of ``h x nominal``,
by at least ``min_snr`` times the median power of that band; the peak's frequency is refined between
bins by the parabola through the log powers of the three nearest bins. With ``choose``, the
harmonic followed is then the strongest at that speed by order^2 x SNR (a higher harmonic's phase
gives the angle with less noise per tooth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np


def safe_speed_range(harmonic: int) -> float:
    """The widest search of harmonic ``harmonic`` kept clear of its neighbours: 0.25 for the first,
    0.8 / (2 harmonic + 1) above (a neighbour starts at 1 / (2 harmonic + 1))."""
    return min(0.25, 0.8 / (2 * harmonic + 1))


@dataclass(frozen=True)
class MeshHarmonic:
    """What a search found: the harmonic (None: none stood out), its frequency in Hz, and the SNR
    of the peak (of the last band tried when nothing stood out)."""

    harmonic: int | None
    frequency: float | None
    snr: float


def find_mesh_harmonic(x: np.ndarray, sample_rate: float, nominal_mesh_hz: float, harmonics: Sequence[int],
                       speed_range: float, min_snr: float, choose: bool = False) -> MeshHarmonic:
    """Search the block ``x`` for the mesh harmonics ``harmonics`` (in order) around the nominal
    mesh frequency; see the module docstring."""
    n = x.size
    nfft = 1 << int(math.ceil(math.log2(4 * n)))
    power = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(n), nfft)) ** 2
    bin_hz = sample_rate / nfft

    def peak(lo: float, hi: float, floor_band: tuple[float, float] | None = None):
        """(frequency, peak over the band's median power) of the highest bin in [lo, hi]."""
        band = np.arange(int(math.ceil(lo / bin_hz)), int(hi / bin_hz) + 1)
        k = int(band[np.argmax(power[band])])
        if k in (band[0], band[-1]):
            return None, 0.0  # the band's edge: no peak inside
        fb = band if floor_band is None else np.arange(int(floor_band[0] / bin_hz), int(floor_band[1] / bin_hz) + 1)
        floor = float(np.median(power[fb]))
        # Between bins: the parabola through the log powers of the three nearest.
        a, b, c = np.log(power[k - 1 : k + 2] + 1e-300)
        shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) < 0 else 0.0
        return (k + shift) * bin_hz, (power[k] / floor if floor > 0 else math.inf)

    # The speed: the first candidate harmonic that stands out within its safe search range.
    speed, snr = None, 0.0
    for i, h in enumerate(harmonics):
        r = speed_range if i == 0 else min(speed_range, safe_speed_range(h))
        f, snr = peak(h * nominal_mesh_hz * (1 - r), h * nominal_mesh_hz * (1 + r))
        if f is not None and snr >= min_snr:
            speed, harmonic = f / h, h
            break
    if speed is None:
        return MeshHarmonic(None, None, float(snr))
    f = speed * harmonic
    if choose:  # the strongest harmonic at that speed, by order^2 x SNR
        best = harmonic * harmonic * snr
        for h in harmonics:
            near = 0.01 * h * speed + 3 * bin_hz
            r = safe_speed_range(h)
            fh, snr_h = peak(h * speed - near, h * speed + near, (h * speed * (1 - r), h * speed * (1 + r)))
            if fh is not None and snr_h >= min_snr and h * h * snr_h > best:
                best, harmonic, f, snr = h * h * snr_h, h, fh, snr_h
    return MeshHarmonic(harmonic, float(f), float(snr))
