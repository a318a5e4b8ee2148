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

import functools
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


# ------------------------------------------------------------------------------------------------
# Autocorrelated features: the chart simulated on a block bootstrap of the healthy series itself
#
# The shape above treats windows as independent. Where the machine drifts (a speed that wanders
# over tens of windows), neighbouring windows' features move together: a CUSUM adds such runs up,
# and each monitor's phase I mean is further off than sqrt(learn) independent windows would make
# it. Both are kept by resampling the healthy design series in blocks (Kunsch 1989; the circular
# block bootstrap of Politis and Romano 1992), each resampled series playing one monitor: its first
# ``learn`` values its phase I (mean and SD, as the monitor estimates them), the rest its phase II,
# where the restarting CUSUM runs. Above the 95th percentile the values come from a generalised
# Pareto fit of the healthy tail, so that the tail goes on beyond the largest healthy value instead
# of stopping at it.


def block_length(values: np.ndarray) -> int:
    """The circular block bootstrap's block length for a series: Politis and White (2004), with the
    correction of Patton, Politis and White (2009); at least 1, at most a tenth of the series.

    The autocorrelation is taken as significant up to the first lag after which K_n = max(5,
    sqrt(log10 n)) lags in a row stay within 2 sqrt(log10 n / n); the spectral sums use the flat-top
    lag window over twice that lag."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    d = x - x.mean()
    longest = max(1, n // 10)
    kn = max(5, int(math.ceil(math.sqrt(math.log10(n)))))
    mmax = min(int(math.ceil(math.sqrt(n))) + kn, n - kn - 1)
    spectrum = np.fft.rfft(d, 2 * n)
    acov = np.fft.irfft(spectrum * np.conj(spectrum))[: mmax + kn + 1] / n
    if not acov[0] > 0:
        return 1
    rho = np.abs(acov / acov[0])
    bound = 2.0 * math.sqrt(math.log10(n) / n)
    m = next((m for m in range(mmax + 1) if np.all(rho[m + 1: m + 1 + kn] < bound)), mmax)
    big_m = min(2 * max(m, 1), mmax)
    lags = np.arange(1, big_m + 1)
    t = lags / big_m
    lam = np.where(t <= 0.5, 1.0, 2.0 * (1.0 - t))
    g = 2.0 * np.sum(lam * lags * acov[lags])
    g0 = acov[0] + 2.0 * np.sum(lam * acov[lags])
    if not g0 > 0 or g == 0.0:
        return 1
    b = (2.0 * g * g / ((4.0 / 3.0) * g0 * g0)) ** (1.0 / 3.0) * n ** (1.0 / 3.0)
    return int(min(max(round(b), 1), longest))


TAIL_QUANTILE = 0.95  # the generalised Pareto tail starts here


@dataclass(frozen=True)
class Tail:
    """The upper tail of a standardised series above its TAIL_QUANTILE: a generalised Pareto fit."""

    threshold: float
    shape: float  # xi (> 0: heavier than exponential)
    scale: float


def upper_tail(z: np.ndarray) -> Tail:
    """The generalised Pareto distribution of the excesses over the TAIL_QUANTILE (maximum
    likelihood, location 0; Pickands 1975, Davison and Smith 1990), its shape at least 0.

    A fit at the 95th percentile of light-tailed data gives a negative shape, a tail that ends (at
    3.6 SD for 5 000 normal values): a design on it would never see the values beyond, which a
    monitor does meet. The normal lies in the exponential (shape 0) domain, so a negative fit is
    replaced by the exponential tail of the same mean excess."""
    from scipy.stats import genpareto

    u = float(np.quantile(z, TAIL_QUANTILE))
    excess = z[z > u] - u
    xi, _, scale = genpareto.fit(excess, floc=0.0)
    if xi < 0.0:
        xi, scale = 0.0, float(np.mean(excess))
    return Tail(threshold=u, shape=float(xi), scale=float(scale))


def block_bootstrap(values: np.ndarray, length: int, series: int, block: int,
                    rng: np.random.Generator, tail: Tail | None = None) -> np.ndarray:
    """``series`` circular block-bootstrap resamples of ``values``, each ``length`` long: (series, length).

    The values are resampled as they are (a jitter would weaken their autocorrelation), except
    that a resampled value above the series' TAIL_QUANTILE is drawn afresh from the generalised
    Pareto fit of the tail within its own rank's share of it (the i-th smallest of m excesses
    between the fit's quantiles (i - 1) / m and i / m: high stays high, and the largest goes on
    into the fitted tail) (``tail``, of the standardised values; by default
    fitted on ``values``), so that the tail goes on beyond the largest healthy value as the data's
    own tail says (a few thousand windows hold a handful of values where an ARL0 of 10 000 is
    decided)."""
    from scipy.stats import genpareto

    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    mu, sd = x.mean(), x.std(ddof=1)
    zx = (x - mu) / sd
    tail = upper_tail(zx) if tail is None else tail
    starts = rng.integers(0, n, (series, -(-length // block)))
    idx = (starts[:, :, None] + np.arange(block)[None, None, :]).reshape(series, -1)[:, :length] % n
    z = zx[idx]
    above = z > tail.threshold
    excess = np.sort(zx[zx > tail.threshold])
    rank = np.searchsorted(excess, z[above], side="right")  # 1..m
    p = (rank - rng.random(rank.size)) / max(excess.size, 1)
    z[above] = tail.threshold + genpareto.ppf(p, tail.shape, scale=tail.scale)
    return mu + sd * z


def restarting_cusum_alarms(y: np.ndarray, k: float, h: float) -> int:
    """Alarms of upper CUSUMs (one per row of standardised values y, restarting at 0 after each)."""
    return int(_restarting_cusum_alarms(np.ascontiguousarray(y, dtype=np.float64), float(k), float(h)))


@functools.cache
def _compiled():
    from numba import njit

    @njit(cache=True, nogil=True)
    def alarms(y, k, h):
        total = 0
        for r in range(y.shape[0]):
            c = 0.0
            for x in y[r]:
                c = max(c + x - k, 0.0)
                if c > h:
                    total += 1
                    c = 0.0
        return total

    return alarms


def _restarting_cusum_alarms(y: np.ndarray, k: float, h: float) -> int:
    return _compiled()(y, k, h)


@dataclass(frozen=True)
class BootstrapDesign:
    """An upper CUSUM's h from the block bootstrap of a healthy series, and what it rests on."""

    h: float
    arl0: float  # the ARL0 the bootstrap monitors reach at h (the target, or less at ``widest``)
    block: int  # block length (windows)
    monitors: int
    windows: int  # phase II windows per bootstrap monitor
    alarms: int  # alarms of the bootstrap monitors at h
    lag1: float  # lag-1 autocorrelation of the healthy series


def bootstrap_cusum_h(streams: list[np.ndarray], learn: int, k: float, arl0: float, monitors: int,
                      windows: int, seed: int = 0, widest: float = 64.0, block: int | None = None) -> BootstrapDesign:
    """h of the restarting upper CUSUM whose alarm rate over bootstrap monitors is 1 / arl0.

    ``streams`` are healthy series of the feature from separate design streams (each its own start
    in the machine's cycle, its own noise): the deterministic part of a stream's windows depends on
    where its windows fall in the cycle, so that each monitor has its own. Each of ``monitors``
    bootstrap monitors picks one stream and resamples it in blocks (the block length of
    :func:`block_length`, the median over the streams) into ``learn + windows`` values; it
    standardises its phase II by the mean and SD (n - 1) of its first ``learn`` values, as the
    ConditionMonitor does, and the CUSUM runs on its phase II. The blocks are at least twice as
    long as the windows a CUSUM adds up before it signals (h / k, with the normal-theory h of the
    ARL0): the block length that is best for the variance of a mean (Politis and White) cuts the
    dependence the CUSUM integrates and, on AR(1) data, designs an ARL0 a quarter short. The same resamples serve every h
    tried, so the alarm count falls with h and the bisection on it is exact for these resamples
    (to 1e-3 in h)."""
    series_in = [np.asarray(v, dtype=float)[np.isfinite(v)] for v in streams]
    if sum(v.size for v in series_in) < max(learn, 30) or min(v.size for v in series_in) < 30:
        raise ValueError(f"the design streams have {[v.size for v in series_in]} finite values: too few "
                         f"for a phase I of {learn}")
    if block is None:
        from diagnostics import arl

        span = arl.solve_limit("cusum", arl0, k=k, sided="upper")[1] / k
        block = max(int(np.median([block_length(v) for v in series_in])), math.ceil(2.0 * span))
    # The tail from all the streams together (each standardised by its own mean and SD): a stream
    # of a few hundred windows holds too few values above its 95th percentile for a tail of its own.
    tail = upper_tail(np.concatenate([(v - v.mean()) / v.std(ddof=1) for v in series_in]))
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(series_in), monitors)
    series = np.empty((monitors, learn + windows))
    for i, v in enumerate(series_in):
        rows = pick == i
        series[rows] = block_bootstrap(v, learn + windows, int(rows.sum()), block, rng, tail)
    phase1 = series[:, :learn]
    y = (series[:, learn:] - phase1.mean(axis=1, keepdims=True)) / phase1.std(axis=1, ddof=1, keepdims=True)
    budget = monitors * windows / arl0  # the alarms allowed
    lag1 = float(np.mean([np.dot(d[:-1], d[1:]) / np.dot(d, d) for d in (v - v.mean() for v in series_in)]))

    def result(h):
        a = restarting_cusum_alarms(y, k, h)
        return BootstrapDesign(h=float(h), arl0=(monitors * windows / a) if a else math.inf, block=block,
                               monitors=monitors, windows=windows, alarms=a, lag1=lag1)

    lo, hi = 0.0, 8.0
    while restarting_cusum_alarms(y, k, hi) > budget:
        if hi >= widest:
            return result(widest)
        lo, hi = hi, min(2.0 * hi, widest)
    while hi - lo > 1e-3:
        mid = 0.5 * (lo + hi)
        if restarting_cusum_alarms(y, k, mid) > budget:
            lo = mid
        else:
            hi = mid
    return result(hi)
