"""Phase I: a frozen baseline (mu0, sigma) designed from healthy feature values.

:func:`design_baseline` estimates the centre line mu0 (the mean) and the process sigma, either
the sample standard deviation (``"sd"``, n - 1) or the average moving range over d2 = 2/sqrt(pi)
(``"moving-range"``, Montgomery sec. 6.4), checks normality (Shapiro-Wilk and Anderson-Darling)
and keeps the data of a normal probability plot and a histogram (the paper's Fig 11). The result
is a :class:`Baseline`: a frozen pydantic model, saved with ``model_dump_json()`` and loaded with
``Baseline.model_validate_json()``, used unchanged in phase II.

A Baseline may hold several features (name -> :class:`FeatureBaseline`), so one monitor can chart
several; ``baseline.mu0``, ``.sigma``, ``.n``, ``.estimator`` and ``.feature`` are those of the
first (primary) feature, so the single-feature case reads simply.

>>> import numpy as np
>>> b = design_baseline(np.random.default_rng(0).normal(0.078, 0.003, 30))
>>> b.feature, b.n, round(b.mu0, 4), round(b.sigma, 5)
('std', 30, 0.0776, 0.00247)
>>> round(b.normality.shapiro_wilk.p_value, 3), b.normality.shapiro_wilk.verdict
(0.688, 'normal')
>>> Baseline.model_validate_json(b.model_dump_json()) == b
True
"""

from __future__ import annotations

import math
import warnings
from typing import Literal, Mapping, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator
from scipy import stats

from diagnostics.errors import GeometryError, InsufficientDataError, ParameterError
from schemas.geometry import Geometry

__all__ = [
    "D2_MOVING_RANGE",
    "Estimator",
    "NormalityTest",
    "Normality",
    "ProbabilityPlot",
    "Histogram",
    "FeatureBaseline",
    "Baseline",
    "design_baseline",
    "estimate_sigma",
]

D2_MOVING_RANGE = 2.0 / math.sqrt(math.pi)
"""d2 for ranges of two: E[|X1 - X2|] / sigma = 2/sqrt(pi) = 1.128379..."""

Estimator = Literal["sd", "moving-range"]
ALPHA = 0.05  # significance level of the normality verdicts


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class NormalityTest(_Frozen):
    """One normality test: its statistic, p-value and the verdict at ``alpha``."""

    test: str
    statistic: float
    p_value: float
    alpha: float = ALPHA
    verdict: Literal["normal", "not normal"]
    note: str = ""


class Normality(_Frozen):
    shapiro_wilk: NormalityTest
    anderson_darling: NormalityTest


class ProbabilityPlot(_Frozen):
    """Normal probability plot: ordered values against Benard's plotting positions
    (i - 0.3)/(n + 0.4) and their standard normal quantiles; the reference line is
    value = mu0 + sigma * quantile (through the mean at 50 %, as in Fig 11b); ``r`` is the
    correlation of the ordered values with the quantiles."""

    values: list[float]
    cumulative_probability: list[float]
    normal_quantile: list[float]
    line_intercept: float
    line_slope: float
    r: float


class Histogram(_Frozen):
    """Histogram (``numpy.histogram`` with Sturges' bins) and the counts a normal
    N(mu0, sigma^2) would give per bin, for the overlay of Fig 11a."""

    edges: list[float]
    counts: list[int]
    normal_expected: list[float]


class FeatureBaseline(_Frozen):
    """The phase I design of one feature."""

    feature: str
    n: int = Field(ge=0)
    mu0: float
    sigma: float = Field(gt=0)
    estimator: Estimator | Literal["given"]
    sd: float | None = None
    moving_range_sigma: float | None = None
    normality: Normality | None = None
    probability_plot: ProbabilityPlot | None = None
    histogram: Histogram | None = None


def _of_primary(field: str) -> property:
    """A read-only attribute of the Baseline that is the primary feature's ``field``."""
    return property(lambda self: getattr(self.primary, field), doc=f"The primary feature's {field}.")


class Baseline(_Frozen):
    """Frozen phase I result: one :class:`FeatureBaseline` per feature, the first is primary, and the
    gear geometry (sample rate, teeth, nominal speed, window) it was learned with: a baseline holds
    only for windows of that geometry."""

    features: dict[str, FeatureBaseline]
    geometry: Geometry = Field(
        default_factory=Geometry,
        description="the geometry the baseline was learned with (a baseline saved without it is the paper's rig)",
    )

    def check_geometry(self, geometry: Geometry) -> None:
        """Raise :class:`~diagnostics.errors.GeometryError` unless ``geometry`` is this baseline's."""
        differ = geometry.mismatch(self.geometry)
        if differ is not None:
            raise GeometryError(f"the baseline was learned with {differ}: another gear geometry than the "
                                f"monitor's ({geometry.describe()})")

    @model_validator(mode="after")
    def _non_empty_and_named(self):
        if not self.features:
            raise ValueError("a Baseline needs at least one feature")
        for name, fb in self.features.items():
            if fb.feature != name:
                raise ValueError(f"feature key {name!r} holds the baseline of {fb.feature!r}")
        return self

    @classmethod
    def given(cls, mu0: float, sigma: float, feature: str = "std", geometry: Geometry | None = None) -> "Baseline":
        """A baseline from known values (no phase I data), e.g. the paper's 0.07839, 0.002845."""
        if not (math.isfinite(mu0)):
            raise ParameterError(f"mu0 must be finite, got {mu0!r}")
        if not (math.isfinite(sigma) and sigma > 0):
            raise ParameterError(f"sigma must be a finite number > 0, got {sigma!r}")
        return cls(features={feature: FeatureBaseline(
            feature=feature, n=0, mu0=float(mu0), sigma=float(sigma), estimator="given")},
            geometry=geometry if geometry is not None else Geometry())

    @property
    def primary(self) -> FeatureBaseline:
        return next(iter(self.features.values()))

    feature = _of_primary("feature")
    mu0 = _of_primary("mu0")
    sigma = _of_primary("sigma")
    n = _of_primary("n")
    estimator = _of_primary("estimator")
    normality = _of_primary("normality")

    def __getitem__(self, feature: str) -> FeatureBaseline:
        try:
            return self.features[feature]
        except KeyError:
            raise KeyError(f"no baseline for feature {feature!r} (have {', '.join(self.features)})") from None


def _sample(values: Sequence[float] | np.ndarray, name: str) -> np.ndarray:
    try:
        x = np.asarray(values, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: values must be numbers") from None
    if x.ndim != 1:
        raise ParameterError(f"{name}: values must be one-dimensional, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        bad = int(np.flatnonzero(~np.isfinite(x))[0])
        raise InsufficientDataError(f"{name}: value {bad} is not finite ({x[bad]!r})")
    if x.size < 2:
        raise InsufficientDataError(f"{name}: a baseline needs at least 2 values, got {x.size}")
    return x


def estimate_sigma(values: Sequence[float] | np.ndarray, estimator: str = "sd") -> float:
    """Process sigma from phase I data: sample SD (n - 1) or mean moving range / d2."""
    x = _sample(values, "estimate_sigma")
    if estimator == "sd":
        return float(np.std(x, ddof=1))
    if estimator == "moving-range":
        return float(np.mean(np.abs(np.diff(x))) / D2_MOVING_RANGE)
    raise ParameterError(f"estimator must be 'sd' or 'moving-range', got {estimator!r}")


def _normality(x: np.ndarray) -> Normality:
    sw = stats.shapiro(x)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "p-value capped": said in the note
        ad = stats.anderson(x, "norm", method="interpolate")
    return Normality(
        shapiro_wilk=NormalityTest(
            test="Shapiro-Wilk", statistic=float(sw.statistic), p_value=float(sw.pvalue),
            verdict="normal" if sw.pvalue > ALPHA else "not normal"),
        anderson_darling=NormalityTest(
            test="Anderson-Darling", statistic=float(ad.statistic), p_value=float(ad.pvalue),
            verdict="normal" if ad.pvalue > ALPHA else "not normal",
            note="p interpolated in Stephens' table for estimated mean and variance; "
                 "clipped to [0.01, 0.15]"),
    )


def _probability_plot(x: np.ndarray, mu0: float, sigma: float) -> ProbabilityPlot:
    n = x.size
    p = (np.arange(1, n + 1) - 0.3) / (n + 0.4)
    q = stats.norm.ppf(p)
    xs = np.sort(x)
    return ProbabilityPlot(values=xs.tolist(), cumulative_probability=p.tolist(),
                           normal_quantile=q.tolist(), line_intercept=mu0, line_slope=sigma,
                           r=float(np.corrcoef(xs, q)[0, 1]))


def _histogram(x: np.ndarray, mu0: float, sigma: float) -> Histogram:
    counts, edges = np.histogram(x, bins="sturges")
    expected = x.size * np.diff(stats.norm.cdf(edges, loc=mu0, scale=sigma))
    return Histogram(edges=edges.tolist(), counts=counts.astype(int).tolist(),
                     normal_expected=expected.tolist())


def _design_one(values, feature: str, estimator: str) -> FeatureBaseline:
    x = _sample(values, feature)
    sd = estimate_sigma(x, "sd")
    mr = estimate_sigma(x, "moving-range")
    sigma = estimate_sigma(x, estimator)
    if not sigma > 0:
        raise InsufficientDataError(
            f"{feature}: the {estimator} estimate of sigma is {sigma!r}; phase I data must vary")
    mu0 = float(np.mean(x))
    return FeatureBaseline(
        feature=feature, n=int(x.size), mu0=mu0, sigma=sigma, estimator=estimator, sd=sd,
        moving_range_sigma=mr,
        normality=_normality(x) if x.size >= 3 else None,
        probability_plot=_probability_plot(x, mu0, sigma),
        histogram=_histogram(x, mu0, sigma),
    )


def design_baseline(values: Sequence[float] | np.ndarray | Mapping[str, Sequence[float]],
                    feature: str = "std", estimator: Estimator = "sd",
                    geometry: Geometry | None = None) -> Baseline:
    """Design a :class:`Baseline` from phase I (healthy) values.

    ``values`` is one feature's values (named ``feature``), or a mapping feature name -> values
    for several features (the first is primary). ``estimator`` picks sigma: ``"sd"`` or
    ``"moving-range"``. ``geometry``: the windows' geometry (default: the paper's rig). Raises :class:`~diagnostics.errors.InsufficientDataError` for fewer
    than 2 values, non-finite values or zero spread.
    """
    if estimator not in ("sd", "moving-range"):
        raise ParameterError(f"estimator must be 'sd' or 'moving-range', got {estimator!r}")
    geometry = geometry if geometry is not None else Geometry()
    if isinstance(values, Mapping):
        if not values:
            raise InsufficientDataError("design_baseline: no features given")
        return Baseline(features={name: _design_one(v, name, estimator) for name, v in values.items()},
                        geometry=geometry)
    return Baseline(features={feature: _design_one(values, feature, estimator)}, geometry=geometry)
