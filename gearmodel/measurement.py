"""The measurement chain between the gearbox and the samples: anti-alias filter, tachometer, noise colour.

The paper samples the model's acceleration directly, with a tach pulse exactly on the cracked tooth's
entry and white noise. A real channel differs (docs/model.md, The measurement chain):

- an analog anti-alias low-pass before the converter: a causal Butterworth of ``antialias_order``
  poles at ``antialias_hz``, applied to the model integrated ``oversample`` times finer than the
  sample rate, then every ``oversample``-th value kept (the converter);
- a tach pulse that fires ``tach_offset`` samples (any real number in [0, one revolution)) after
  the cracked tooth enters the mesh, with Gaussian timing jitter of SD ``tach_jitter`` samples
  (its delay is taken at >= 0: the pulse never comes before its revolution starts; revolutions
  that start before t = 0 have none, so the pulses of a stationary stream do not depend on how
  long the discarded start-up was);
- noise that is white, pink (1/f) or band-limited (``noise_band``), of the same variance.

Every stage carries its state from block to block, so blocks of any sizes give the same samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

NOISE_COLOURS = ("white", "pink", "band")
# Pink (1/f) noise filter, J. O. Smith, "Spectral Audio Signal Processing", Example: Synthesis of
# 1/f noise: a 3-pole, 3-zero fit of the -3 dB/octave slope within 0.1 dB from about 0.0009 fs to
# 0.4 fs (30 Hz to 12 kHz at 30.8 kHz).
PINK_B = (0.049922035, -0.095993537, 0.050612699, -0.004408786)
PINK_A = (1.0, -2.494956002, 2.017265875, -0.522189400)


@dataclass(frozen=True)
class MeasurementChain:
    """What stands between the model and the samples; the default is the paper's (none of it)."""

    antialias_hz: float | None = None
    antialias_order: int = 4
    oversample: int = 4
    tach_offset: float = 0.0
    tach_jitter: float = 0.0
    noise_colour: str = "white"
    noise_band: tuple[float, float] = (2000.0, 5000.0)

    def check(self, fs: float, samples_per_rev: float) -> None:
        """ValueError naming the first setting that cannot hold at sample rate fs."""
        if self.antialias_hz is not None:
            if not (math.isfinite(self.antialias_hz) and 0.0 < self.antialias_hz < fs / 2):
                raise ValueError(f"antialias cut-off must be in (0, {fs / 2:g}) Hz, got {self.antialias_hz!r}")
            if not (isinstance(self.antialias_order, int) and 1 <= self.antialias_order <= 12):
                raise ValueError(f"antialias order must be an integer in [1, 12], got {self.antialias_order!r}")
            if not (isinstance(self.oversample, int) and 1 <= self.oversample <= 32):
                raise ValueError(f"oversample must be an integer in [1, 32], got {self.oversample!r}")
        if not (math.isfinite(self.tach_offset) and 0.0 <= self.tach_offset < samples_per_rev):
            raise ValueError(f"tach offset must be in [0, {samples_per_rev:g}) samples (one revolution), "
                             f"got {self.tach_offset!r}")
        if not (math.isfinite(self.tach_jitter) and 0.0 <= self.tach_jitter):
            raise ValueError(f"tach jitter must be >= 0 samples, got {self.tach_jitter!r}")
        if self.noise_colour not in NOISE_COLOURS:
            raise ValueError(f"noise colour must be one of {', '.join(NOISE_COLOURS)}, got {self.noise_colour!r}")
        lo, hi = self.noise_band
        if not (0.0 < lo < hi < fs / 2):
            raise ValueError(f"noise band must be 0 < low < high < {fs / 2:g} Hz, got {self.noise_band!r}")

    @property
    def model_steps(self) -> int:
        """Model steps per sample: ``oversample`` with an anti-alias filter, else 1 (the paper's step)."""
        return self.oversample if self.antialias_hz is not None else 1

    @property
    def is_paper(self) -> bool:
        return self == MeasurementChain()


class AntiAliasFilter:
    """Causal Butterworth low-pass at the model's rate, its state carried from block to block."""

    def __init__(self, cutoff_hz: float, order: int, model_fs: float) -> None:
        from scipy.signal import butter

        self.sos = butter(order, cutoff_hz, btype="low", fs=model_fs, output="sos")
        self._zi = np.zeros((self.sos.shape[0], 2))

    def apply(self, x: np.ndarray) -> np.ndarray:
        from scipy.signal import sosfilt

        if x.size == 0:
            return np.zeros(0)
        y, self._zi = sosfilt(self.sos, x, zi=self._zi)
        return y

    def steady(self, period: np.ndarray, repeats: int = 3) -> np.ndarray:
        """The filter's periodic steady-state output for a periodic input (one period given)."""
        from scipy.signal import sosfilt

        return sosfilt(self.sos, np.tile(period, repeats))[-period.size :]


class Tachometer:
    """Pulse indices from the revolution count, with offset and jitter, carried across blocks.

    ``revolutions`` are the pinion revolutions at each model step (whole numbers at the cracked
    tooth's entry); a revolution's start is interpolated between the two steps that bracket it.
    """

    def __init__(self, offset: float, jitter: float, steps_per_sample: int, seed: int, last_revolutions: float):
        self.offset, self.jitter, self.steps = float(offset), float(jitter), int(steps_per_sample)
        self._rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x7AC4,)))
        self._last = float(last_revolutions)
        self._pending = np.zeros(0, dtype=np.int64)

    def pulses(self, model_index: np.ndarray, revolutions: np.ndarray, end_sample: int) -> np.ndarray:
        """Pulses (sample indices) before ``end_sample`` of the samples produced so far."""
        if model_index.size:
            rev = np.concatenate([[self._last], revolutions])
            whole = np.floor(rev + 1e-9)
            at = np.flatnonzero(np.diff(whole) > 0)
            span = rev[at + 1] - rev[at]
            frac = np.clip(np.divide(whole[at + 1] - rev[at], span, out=np.ones_like(span), where=span > 0), 0.0, 1.0)
            start = (model_index[at] - 1 + frac) / self.steps  # in samples
            start = start[start >= -1e-9]  # revolutions that start before t = 0 (the start-up) have no pulse
            delay = self.offset + (self.jitter * self._rng.standard_normal(start.size) if self.jitter > 0 else 0.0)
            fired = np.ceil(start + np.maximum(delay, 0.0) - 1e-9).astype(np.int64)
            self._pending = np.sort(np.concatenate([self._pending, fired]))
            self._last = float(revolutions[-1])
        cut = int(np.searchsorted(self._pending, end_sample))
        out, self._pending = self._pending[:cut], self._pending[cut:]
        return out[out >= 0]


class ColouredNoise:
    """Gaussian noise of a given variance, white, pink or band-limited, one stream across blocks."""

    def __init__(self, variance: float, seed: int, colour: str, fs: float, band: tuple[float, float]) -> None:
        from scipy.signal import butter, sosfilt, tf2sos

        if not (isinstance(variance, (int, float)) and math.isfinite(variance) and variance >= 0):
            raise ValueError(f"noise variance must be a finite number >= 0, got {variance!r}")
        if colour not in ("pink", "band"):
            raise ValueError(f"coloured noise is pink or band, got {colour!r}")
        self.variance, self.seed, self.colour = float(variance), seed, colour
        self._rng = np.random.default_rng(seed)
        if colour == "pink":
            self.sos = tf2sos(PINK_B, PINK_A)
        else:
            self.sos = butter(2, band, btype="bandpass", fs=fs, output="sos")
        impulse = np.zeros(1 << 16)
        impulse[0] = 1.0
        power = float(np.sum(sosfilt(self.sos, impulse) ** 2))  # output variance per unit white variance
        self._scale = math.sqrt(self.variance / power)
        # Start the filter in its stationary state: run it over a warm-up long beside its memory.
        _, self._zi = sosfilt(self.sos, self._rng.standard_normal(1 << 15), zi=np.zeros((self.sos.shape[0], 2)))

    def draw(self, n: int) -> np.ndarray:
        from scipy.signal import sosfilt

        if n == 0:
            return np.zeros(0)
        y, self._zi = sosfilt(self.sos, self._rng.standard_normal(n), zi=self._zi)
        return self._scale * y


def make_noise(variance: float | None, seed: int, chain: MeasurementChain, fs: float):
    """The chain's noise source (GaussianNoise when white: the paper's stream), or None without noise."""
    from gearmodel.noise import GaussianNoise

    if variance is None:
        return None
    if chain.noise_colour == "white":
        return GaussianNoise(variance, seed)
    return ColouredNoise(variance, seed, chain.noise_colour, fs, chain.noise_band)
