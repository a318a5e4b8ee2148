"""Chart limits from healthy data: the feature's own distribution, corrected for the phase I size.

Normal-theory limits assume the standardised feature is N(0, 1) with known mean and SD. Neither
holds: FM4 and NA4 are skewed and heavy-tailed, and the monitor estimates the mean and SD from
``learn`` phase I windows, so every monitor's chart sees y = a z + c, with z the feature's shape,
a = sigma / sigma_hat and c = (mu - mu_hat) / sigma_hat random per monitor. Its alarm rate is convex
in (a, c), so on average it alarms more often than designed (Jensen), the more so the further out
the limit.

Here the limit is solved so that the *average* alarm rate over monitors is 1 / ARL0:

- the shape z comes from a healthy design set (feature values of healthy windows, never scored),
  as a kernel density with variance kept (Silverman's bandwidth, the points shrunk by
  1 / sqrt(1 + bw^2));
- (mu_hat, sigma_hat) are drawn by resampling ``learn`` values from the design set (``draws``
  times, a fixed generator), which is what each monitor's phase I does;
- the one-sided upper CUSUM's ARL for each draw is the Brook & Evans (1972) Markov chain on
  [0, h] (``states`` states), the Shewhart chart's alarm rate the two tails of the distribution;
  the limit (h, or K) is found by Brent's method on the log of the mean rate.

A chart that restarts after each signal (CusumSpec reset=True) then raises, over a long run,
windows / ARL0 alarms: the design is checked that way through the ConditionMonitor
(study.robustness.arl0_check).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq
from scipy.special import ndtr

GRID = np.linspace(-12.0, 40.0, 2601)  # standardised values where the shape's CDF is tabulated


@dataclass(frozen=True)
class Shape:
    """The standardised healthy distribution of a feature, and the phase I estimates' spread."""

    cdf: np.ndarray  # CDF of the standardised feature on GRID
    a: np.ndarray  # (draws,) sigma / sigma_hat
    c: np.ndarray  # (draws,) (mu - mu_hat) / sigma_hat
    n: int  # design values
    skewness: float
    excess_kurtosis: float

    def rate_above(self, t: np.ndarray) -> np.ndarray:
        """P(y > t) per draw: (draws, len(t))."""
        u = (np.asarray(t, dtype=float)[None, :] - self.c[:, None]) / self.a[:, None]
        return 1.0 - np.interp(u, GRID, self.cdf, left=0.0, right=1.0)

    def cdf_of_y(self, t: np.ndarray, draw: int) -> np.ndarray:
        return np.interp((t - self.c[draw]) / self.a[draw], GRID, self.cdf, left=0.0, right=1.0)


def shape(values: np.ndarray, learn: int, draws: int = 100, seed: int = 0) -> Shape:
    """The shape of healthy ``values`` (one feature, or (n, components) pooled per component)."""
    x = np.asarray(values, dtype=float)
    x = x.reshape(x.shape[0], -1)
    x = x[np.all(np.isfinite(x), axis=1)]
    if x.shape[0] < max(learn, 30):
        raise ValueError(f"the design set has {x.shape[0]} finite values, fewer than the phase I's {learn}")
    mu, sd = x.mean(axis=0), x.std(axis=0, ddof=1)
    z = ((x - mu) / sd).ravel()
    n = z.size
    bw = 1.06 * n ** -0.2
    s = 1.0 / math.sqrt(1.0 + bw * bw)
    # CDF of the variance-keeping kernel density, on the grid (chunks: n x grid can be large).
    # Binned to 1/50 of the bandwidth first (a shift of at most 1 % of a kernel's width).
    step = s * bw / 50.0
    bins = np.round(s * z / step)
    centres, counts = np.unique(bins, return_counts=True)
    cdf = ndtr((GRID[:, None] - centres[None, :] * step) / (s * bw)) @ counts / n
    rng = np.random.default_rng(seed)
    column = rng.integers(0, x.shape[1], draws)
    picks = rng.integers(0, x.shape[0], (draws, learn))
    sample = (x[picks, column[:, None]] - mu[column, None]) / sd[column, None]  # standardised phase I draws
    mu_hat, sd_hat = sample.mean(axis=1), sample.std(axis=1, ddof=1)
    zc = z - z.mean()
    return Shape(cdf=cdf, a=1.0 / sd_hat, c=-mu_hat / sd_hat, n=n,
                 skewness=float(np.mean(zc**3) / np.mean(zc**2) ** 1.5),
                 excess_kurtosis=float(np.mean(zc**4) / np.mean(zc**2) ** 2 - 3.0))


def upper_cusum_arls(shape: Shape, k: float, h: float, states: int = 100) -> np.ndarray:
    """In-control ARL of the upper CUSUM (restarting at 0) for every phase I draw (Brook & Evans)."""
    w = 2.0 * h / (2 * states - 1)
    d = np.arange(-states, states)
    u = (((d + 0.5) * w + k)[None, :] - shape.c[:, None]) / shape.a[:, None]
    g = np.interp(u, GRID, shape.cdf, left=0.0, right=1.0)  # G(d) = F((d + 1/2) w + k), per draw
    i = np.arange(states)
    diff = i[None, :] - i[:, None] + states  # j - i, offset
    P = g[:, diff] - g[:, diff - 1]
    P[:, :, 0] = g[:, states - i]
    arl = np.linalg.solve(np.eye(states)[None] - P, np.ones((len(shape.a), states, 1)))
    return arl[:, 0, 0]


def cusum_h(shape: Shape, k: float, arl0: float, widest: float = 64.0) -> tuple[float, float]:
    """(h, ARL0) of the upper CUSUM whose alarm rate, averaged over phase I draws, is 1 / arl0.

    When even h = ``widest`` alarms more often (a tail so heavy, or a phase I so short, that single
    windows beyond every reasonable h are likely), that h and the ARL0 it does reach are returned."""
    def mean_arl(h):
        return 1.0 / np.mean(1.0 / np.maximum(upper_cusum_arls(shape, k, h), 1.0))

    def gap(h):
        return math.log(arl0 / mean_arl(h))

    hi = 8.0
    while gap(hi) > 0.0:  # a heavy tail or a short phase I needs a wider bracket
        if hi >= widest:
            return widest, float(mean_arl(widest))
        hi *= 2.0
    return float(brentq(gap, 0.5, hi, xtol=1e-4)), arl0


def normal_shape(learn: int, draws: int = 100, seed: int = 0) -> Shape:
    """The shape of a feature that is Gaussian by construction (a projection linear in the noise):
    the normal CDF, with the same phase I draws as ``shape``."""
    rng = np.random.default_rng(seed)
    sample = rng.standard_normal((draws, learn))
    mu_hat, sd_hat = sample.mean(axis=1), sample.std(axis=1, ddof=1)
    return Shape(cdf=ndtr(GRID), a=1.0 / sd_hat, c=-mu_hat / sd_hat, n=0, skewness=0.0, excess_kurtosis=0.0)


def shewhart_K(shape: Shape, arl0: float) -> float:
    """K of the two-sided Shewhart chart whose mean alarm rate over phase I draws is 1 / arl0."""
    def gap(K):
        rate = np.mean(shape.rate_above(np.array([K]))[:, 0] + 1.0 - shape.rate_above(np.array([-K]))[:, 0])
        return math.log(max(rate, 1e-300) * arl0)

    return float(brentq(gap, 1.0, 30.0, xtol=1e-6))
