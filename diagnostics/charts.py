"""Online control charts: Shewhart (individuals / X-bar, run rules), EWMA and tabular CUSUM.

One small class per chart. The constructor arguments are stored under the same public names, the
running state is private (``_reset()`` clears it), ``update(x)`` returns an immutable
:class:`PlottedPoint`, and ``state()`` / ``Cls.from_state(d)`` round-trip the chart through JSON
exactly, so a restarted monitor produces the same next points, to the bit.

References
----------
- Paper Eq 13-15 (Shewhart), Eq 16-19 (EWMA with exact time-varying limits).
- D. C. Montgomery, *Introduction to Statistical Quality Control*, ch. 6 and 9 (tabular CUSUM
  with K = k*sigma, H = h*sigma; EWMA; Western Electric rules, sec. 5.3.6).
- L. S. Nelson (1984), "The Shewhart control chart - tests for special causes", J. Qual. Technol.
  16(4), 237-239 (the eight Nelson tests).
- J. M. Lucas, R. B. Crosier (1982), "Fast initial response for CUSUM quality-control schemes",
  Technometrics 24(3), 199-205 (head start).
- S. H. Steiner (1999), "EWMA control charts with time-varying control limits and fast initial
  response", J. Qual. Technol. 31(1), 75-86 (the EWMA FIR used here).

>>> c = EwmaChart(mu0=10.0, sigma=1.0, lam=0.1, L=2.7)
>>> p = c.update(9.45)
>>> round(p.statistic, 4), round(p.ucl, 2), p.out_of_control
(9.945, 10.27, False)
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import Annotated, Any, ClassVar, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

from diagnostics.errors import ObservationError, ParameterError, StateError

__all__ = [
    "PlottedPoint",
    "ControlChart",
    "ShewhartChart",
    "EwmaChart",
    "CusumChart",
    "CHARTS",
    "RULE_SETS",
    "ShewhartSpec",
    "EwmaSpec",
    "CusumSpec",
    "ChartSpec",
    "chart_from_spec",
]


@dataclass(frozen=True, slots=True)
class PlottedPoint:
    """One plotted point of a chart (on the wire, a point of a gearbox's chart is schemas.messages.ChartPoint).

    ``i`` counts points from 1. ``lcl`` is ``None`` for an upper one-sided chart. ``direction`` is
    ``"above"`` / ``"below"`` when out of control on that side (``None`` otherwise, or for a run
    rule without a side). ``extra`` holds chart-specific values (CUSUM ``c_plus``/``c_minus``,
    the names of the run rules that fired).
    """

    i: int
    x: float
    statistic: float
    cl: float
    ucl: float
    lcl: float | None
    out_of_control: bool
    direction: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """A flat JSON-safe dict: the fields, then the entries of ``extra``."""
        d = {
            "i": self.i,
            "x": self.x,
            "statistic": self.statistic,
            "cl": self.cl,
            "ucl": self.ucl,
            "lcl": self.lcl,
            "out_of_control": self.out_of_control,
            "direction": self.direction,
        }
        d.update(self.extra)
        return d


def _number(name: str, value: Any) -> float:
    if isinstance(value, bool):
        raise ParameterError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None


def _positive(name: str, value: float) -> float:
    value = _number(name, value)
    if not (math.isfinite(value) and value > 0):
        raise ParameterError(f"{name} must be a finite number > 0, got {value!r}")
    return value


def _finite(name: str, value: float) -> float:
    value = _number(name, value)
    if not math.isfinite(value):
        raise ParameterError(f"{name} must be a finite number, got {value!r}")
    return value


def _choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    if value not in allowed:
        raise ParameterError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")
    return value


class ControlChart:
    """What every chart shares: parameters, JSON state, the observation check.

    A subclass sets ``name`` and ``_param_names`` (its constructor arguments, in order), and
    implements ``_reset()``, ``update(x)``, ``_running()`` (its running state as a JSON-safe dict)
    and ``_restore(d)`` (the inverse).
    """

    name: ClassVar[str]
    _param_names: ClassVar[tuple[str, ...]]

    mu0: float
    sigma: float

    def params(self) -> dict[str, Any]:
        """The constructor arguments, JSON-safe (``type(c)(**c.params())`` is a fresh copy)."""
        out = {}
        for n in self._param_names:
            v = getattr(self, n)
            out[n] = list(v) if isinstance(v, tuple) else v
        return out

    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly where this chart stands (JSON-safe)."""
        return {"chart": self.name, "params": self.params(), "running": self._running()}

    @classmethod
    def from_state(cls, d: dict[str, Any]) -> "ControlChart":
        """Rebuild a chart from :meth:`state`; called on the base class it picks the right chart."""
        try:
            target = CHARTS[d["chart"]]
            params, running = d["params"], d["running"]
        except (KeyError, TypeError) as exc:
            raise StateError(f"not a chart state (missing or unknown {exc})") from exc
        if cls is not ControlChart and target is not cls:
            raise StateError(f"state is of a {d['chart']!r} chart, not {cls.name!r}")
        try:
            chart = target(**params)
            chart._restore(running)
        except (KeyError, TypeError, ValueError) as exc:
            raise StateError(f"bad running state for a {target.name!r} chart: {exc}") from exc
        return chart

    def _observation(self, x: float) -> float:
        try:
            x = float(x)
        except (TypeError, ValueError):
            raise ObservationError(f"{self.name} chart: observation must be a number, got {x!r}") from None
        if not math.isfinite(x):
            raise ObservationError(f"{self.name} chart: observation must be finite, got {x!r}")
        return x

    def __repr__(self) -> str:
        args = ", ".join(f"{n}={getattr(self, n)!r}" for n in self._param_names)
        return f"{type(self).__name__}({args})"


# ----------------------------------------------------------------------------------------------
# Shewhart


def _beyond_limits(u: list[float], K: float) -> str | None:
    if u[-1] > K:
        return "above"
    if u[-1] < -K:
        return "below"
    return None


def _m_of_n_beyond(m: int, n: int, level: float):
    """m of the last n points beyond ``level`` sigma on one side, the newest among them."""

    def rule(u: list[float], K: float) -> str | None:
        tail = u[-n:]
        if u[-1] > level and sum(v > level for v in tail) >= m:
            return "above"
        if u[-1] < -level and sum(v < -level for v in tail) >= m:
            return "below"
        return None

    return rule


def _run_same_side(n: int):
    def rule(u: list[float], K: float) -> str | None:
        if len(u) < n:
            return None
        tail = u[-n:]
        if all(v > 0 for v in tail):
            return "above"
        if all(v < 0 for v in tail):
            return "below"
        return None

    return rule


def _trend(u: list[float], K: float) -> str | None:
    """Six points in a row steadily increasing or decreasing (Nelson test 3)."""
    if len(u) < 6:
        return None
    d = [b - a for a, b in zip(u[-6:-1], u[-5:])]
    if all(v > 0 for v in d):
        return "above"
    if all(v < 0 for v in d):
        return "below"
    return None


def _alternating(u: list[float], K: float) -> str | None:
    """Fourteen points in a row alternating up and down (Nelson test 4); no side."""
    if len(u) < 14:
        return None
    d = [b - a for a, b in zip(u[-14:-1], u[-13:])]
    if all(d[j] * d[j + 1] < 0 for j in range(len(d) - 1)):
        return "none"
    return None


def _within_one_sigma(u: list[float], K: float) -> str | None:
    """Fifteen points in a row within 1 sigma of the centre line, either side (Nelson test 7)."""
    if len(u) >= 15 and all(abs(v) < 1.0 for v in u[-15:]):
        return "none"
    return None


def _none_within_one_sigma(u: list[float], K: float) -> str | None:
    """Eight points in a row beyond 1 sigma, either side, none within (Nelson test 8)."""
    if len(u) >= 8 and all(abs(v) > 1.0 for v in u[-8:]):
        return "none"
    return None


# Rule name -> test on the standardized history u (newest last) and K; returns "above", "below",
# "none" (fired, no side) or None. Zones are at 1, 2, 3 sigma of the plotted statistic; test 1
# uses the chart's own K-sigma limits.
_RULES = {
    "WE1": _beyond_limits,  # one point beyond the limits
    "WE2": _m_of_n_beyond(2, 3, 2.0),  # two of three beyond 2 sigma, same side
    "WE3": _m_of_n_beyond(4, 5, 1.0),  # four of five beyond 1 sigma, same side
    "WE4": _run_same_side(8),  # eight in a row on one side of the centre line
    "N1": _beyond_limits,
    "N2": _run_same_side(9),
    "N3": _trend,
    "N4": _alternating,
    "N5": _m_of_n_beyond(2, 3, 2.0),
    "N6": _m_of_n_beyond(4, 5, 1.0),
    "N7": _within_one_sigma,
    "N8": _none_within_one_sigma,
}
RULE_SETS: dict[str, tuple[str, ...]] = {
    "western_electric": ("WE1", "WE2", "WE3", "WE4"),
    "nelson": ("N1", "N2", "N3", "N4", "N5", "N6", "N7", "N8"),
}
_HISTORY = 15  # the longest rule (N7) looks at 15 points


class ShewhartChart(ControlChart):
    """Shewhart chart of individuals (``subgroup=1``) or of subgroup means (X-bar), Eq 13-15.

    CL = mu0, UCL/LCL = mu0 +/- K*sigma/sqrt(subgroup). With ``subgroup > 1`` the chart takes
    single observations and plots once per completed subgroup: ``update`` returns ``None`` while
    a subgroup is filling. ``rules`` adds run rules: ``"western_electric"`` (WE1-WE4),
    ``"nelson"`` (N1-N8) or a list of rule names; the rules that fired are in
    ``point.extra["rules"]``.
    """

    name = "shewhart"
    _param_names = ("mu0", "sigma", "K", "subgroup", "rules")

    def __init__(self, mu0: float, sigma: float, K: float = 3.0, subgroup: int = 1,
                 rules: str | list[str] | tuple[str, ...] | None = None):
        self.mu0 = _finite("mu0", mu0)
        self.sigma = _positive("sigma", sigma)
        self.K = _positive("K", K)
        if isinstance(subgroup, bool) or int(subgroup) != subgroup or subgroup < 1:
            raise ParameterError(f"subgroup must be an integer >= 1, got {subgroup!r}")
        self.subgroup = int(subgroup)
        if rules is None:
            names: tuple[str, ...] = ()
        elif isinstance(rules, str):
            names = RULE_SETS.get(rules, ())
            if not names:
                raise ParameterError(
                    f"rules must be one of {', '.join(map(repr, RULE_SETS))} or a list of rule "
                    f"names, got {rules!r}")
        else:
            rules = tuple(rules)
            unknown = [r for r in rules if r not in _RULES]
            if unknown or not rules:
                raise ParameterError(
                    f"rules: unknown rule name(s) {unknown!r}; known: {', '.join(_RULES)}")
            names = rules
        self.rules = rules
        self._rule_names = names
        self._sigma_x = self.sigma / math.sqrt(self.subgroup)
        self._ucl = self.mu0 + self.K * self._sigma_x
        self._lcl = self.mu0 - self.K * self._sigma_x
        self._reset()

    def _reset(self) -> None:
        self._i = 0
        self._pending: list[float] = []
        self._history: deque[float] = deque(maxlen=_HISTORY)

    def update(self, x: float) -> PlottedPoint | None:
        x = self._observation(x)
        if self.subgroup > 1:
            self._pending.append(x)
            if len(self._pending) < self.subgroup:
                return None
            x = math.fsum(self._pending) / self.subgroup
            self._pending = []
        self._i += 1
        if x > self._ucl:
            direction = "above"
        elif x < self._lcl:
            direction = "below"
        else:
            direction = None
        if not self._rule_names:
            return PlottedPoint(self._i, x, x, self.mu0, self._ucl, self._lcl,
                              direction is not None, direction)
        self._history.append((x - self.mu0) / self._sigma_x)
        u = list(self._history)
        fired = []
        for name in self._rule_names:
            side = _RULES[name](u, self.K)
            if side is not None:
                fired.append(name)
                if direction is None and side != "none":
                    direction = side
        return PlottedPoint(self._i, x, x, self.mu0, self._ucl, self._lcl, bool(fired), direction,
                          {"rules": fired})

    def _running(self) -> dict[str, Any]:
        return {"i": self._i, "pending": list(self._pending), "history": list(self._history)}

    def _restore(self, d: dict[str, Any]) -> None:
        self._i = int(d["i"])
        self._pending = [float(v) for v in d["pending"]]
        self._history = deque((float(v) for v in d["history"]), maxlen=_HISTORY)


# ----------------------------------------------------------------------------------------------
# EWMA


def ewma_fir_factor(i: int, fir_f: float) -> float:
    """Steiner's (1999) FIR narrowing of the EWMA limits at point i: 1 - (1-f)^(1 + a(i-1)).

    ``a`` is chosen so that the narrowing has fallen to 1 % at point 20:
    (1-f)^(1 + 19a) = 0.01, i.e. a = (log(0.01)/log(1-f) - 1)/19.
    """
    a = (math.log(0.01) / math.log1p(-fir_f) - 1.0) / 19.0
    return 1.0 - (1.0 - fir_f) ** (1.0 + a * (i - 1))


def ewma_limit_factor(i: int, lam: float, limits: str) -> float:
    """sigma_z(i)/sigma: sqrt(lam/(2-lam) * (1-(1-lam)^(2i))) (Eq 17), or its limit i -> inf."""
    q = lam / (2.0 - lam)
    if limits == "asymptotic":
        return math.sqrt(q)
    return math.sqrt(q * (1.0 - (1.0 - lam) ** (2 * i)))


class EwmaChart(ControlChart):
    """EWMA chart, Eq 16-19: z_i = lam*x_i + (1-lam)*z_(i-1), z_0 = mu0.

    ``limits="exact"`` (default, as the paper) uses the time-varying limits
    mu0 +/- L*sigma*sqrt(lam/(2-lam)*(1-(1-lam)^(2i))); ``"asymptotic"`` the constant ones.
    ``fir=True`` narrows the limits at start-up by Steiner's factor (see
    :func:`ewma_fir_factor`, ``fir_f`` = f). ``sided="upper"`` signals only above the UCL
    (``lcl`` is then ``None``).
    """

    name = "ewma"
    _param_names = ("mu0", "sigma", "lam", "L", "limits", "fir", "fir_f", "sided")

    def __init__(self, mu0: float, sigma: float, lam: float = 0.2, L: float = 3.0,
                 limits: str = "exact", fir: bool = False, fir_f: float = 0.5,
                 sided: str = "two"):
        self.mu0 = _finite("mu0", mu0)
        self.sigma = _positive("sigma", sigma)
        lam = _number("lam", lam)
        if not (0.0 < lam <= 1.0):
            raise ParameterError(f"lam must be in (0, 1], got {lam!r}")
        self.lam = lam
        self.L = _positive("L", L)
        self.limits = _choice("limits", limits, ("exact", "asymptotic"))
        self.fir = bool(fir)
        fir_f = _number("fir_f", fir_f)
        if not (0.0 < fir_f < 1.0):
            raise ParameterError(f"fir_f must be in (0, 1), got {fir_f!r}")
        self.fir_f = fir_f
        self.sided = _choice("sided", sided, ("two", "upper"))
        self._reset()

    def _reset(self) -> None:
        self._i = 0
        self._z = self.mu0

    def half_width(self, i: int) -> float:
        """Distance of the control limits from the centre line at point i (data units)."""
        w = self.L * self.sigma * ewma_limit_factor(i, self.lam, self.limits)
        if self.fir:
            w *= ewma_fir_factor(i, self.fir_f)
        return w

    def update(self, x: float) -> PlottedPoint:
        x = self._observation(x)
        self._i += 1
        self._z = z = self.lam * x + (1.0 - self.lam) * self._z
        w = self.half_width(self._i)
        ucl = self.mu0 + w
        if z > ucl:
            direction = "above"
        elif self.sided == "two" and z < self.mu0 - w:
            direction = "below"
        else:
            direction = None
        lcl = self.mu0 - w if self.sided == "two" else None
        return PlottedPoint(self._i, x, z, self.mu0, ucl, lcl, direction is not None, direction)

    def _running(self) -> dict[str, Any]:
        return {"i": self._i, "z": self._z}

    def _restore(self, d: dict[str, Any]) -> None:
        self._i = int(d["i"])
        self._z = float(d["z"])


# ----------------------------------------------------------------------------------------------
# CUSUM


class CusumChart(ControlChart):
    """Tabular CUSUM (Page; Montgomery sec. 9.1) with k and h in sigma units.

    C+_i = max(0, C+_(i-1) + x_i - (mu0 + K)), C-_i = max(0, C-_(i-1) + (mu0 - K) - x_i),
    K = k*sigma, H = h*sigma; out of control when C+ > H or C- > H. The point's ``statistic`` is
    C+ when C+ >= C-, else -C- (so one line plots both sides against ``ucl`` = H,
    ``lcl`` = -H); ``extra`` has ``c_plus``, ``c_minus`` and ``n_plus``/``n_minus``, the number
    of consecutive points each sum has been non-zero (its count back to the likely shift onset).
    ``head_start`` (sigma units, Lucas & Crosier FIR) is the starting value of both sums;
    ``reset=True`` puts both back to it after a signal. ``sided="upper"`` signals on C+ only.
    """

    name = "cusum"
    _param_names = ("mu0", "sigma", "k", "h", "head_start", "reset", "sided")

    def __init__(self, mu0: float, sigma: float, k: float = 0.5, h: float = 5.0,
                 head_start: float = 0.0, reset: bool = False, sided: str = "two"):
        self.mu0 = _finite("mu0", mu0)
        self.sigma = _positive("sigma", sigma)
        k = _number("k", k)
        if not (math.isfinite(k) and k >= 0):
            raise ParameterError(f"k must be a finite number >= 0, got {k!r}")
        self.k = k
        self.h = _positive("h", h)
        head_start = _number("head_start", head_start)
        if not (0.0 <= head_start < self.h):
            raise ParameterError(f"head_start must be in [0, h) = [0, {self.h!r}), got {head_start!r}")
        self.head_start = head_start
        self.reset = bool(reset)
        self.sided = _choice("sided", sided, ("two", "upper"))
        self._K = self.k * self.sigma
        self._H = self.h * self.sigma
        self._reset()

    def _reset(self) -> None:
        self._i = 0
        self._c_plus = self._c_minus = self.head_start * self.sigma
        self._n_plus = self._n_minus = 0

    def update(self, x: float) -> PlottedPoint:
        x = self._observation(x)
        self._i += 1
        cp = self._c_plus + (x - self.mu0 - self._K)
        cm = self._c_minus + (self.mu0 - self._K - x)
        if cp > 0.0:
            self._n_plus += 1
        else:
            cp, self._n_plus = 0.0, 0
        if cm > 0.0:
            self._n_minus += 1
        else:
            cm, self._n_minus = 0.0, 0
        self._c_plus, self._c_minus = cp, cm
        two = self.sided == "two"
        if cp > self._H:
            direction = "above"
        elif two and cm > self._H:
            direction = "below"
        else:
            direction = None
        extra = {"c_plus": cp, "c_minus": cm, "n_plus": self._n_plus, "n_minus": self._n_minus}
        statistic = cp if (cp >= cm or not two) else -cm
        point = PlottedPoint(self._i, x, statistic, 0.0, self._H, -self._H if two else None,
                           direction is not None, direction, extra)
        if direction is not None and self.reset:
            i = self._i
            self._reset()
            self._i = i
        return point

    def _running(self) -> dict[str, Any]:
        return {"i": self._i, "c_plus": self._c_plus, "c_minus": self._c_minus,
                "n_plus": self._n_plus, "n_minus": self._n_minus}

    def _restore(self, d: dict[str, Any]) -> None:
        self._i = int(d["i"])
        self._c_plus = float(d["c_plus"])
        self._c_minus = float(d["c_minus"])
        self._n_plus = int(d["n_plus"])
        self._n_minus = int(d["n_minus"])


CHARTS: dict[str, type[ControlChart]] = {
    "shewhart": ShewhartChart,
    "ewma": EwmaChart,
    "cusum": CusumChart,
}


# ----------------------------------------------------------------------------------------------
# Configuration: a chart named with its parameters, as a monitor config holds it


class _SpecBase(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    def params(self) -> dict[str, Any]:
        return self.model_dump(exclude={"chart"})

    def build(self, mu0: float, sigma: float) -> ControlChart:
        """The chart this spec names, centred on mu0 with process sigma."""
        return CHARTS[self.chart](mu0, sigma, **self.params())

    @model_validator(mode="after")
    def _check_with_the_chart(self):
        # The chart's constructor is the one place that knows the allowed ranges.
        self.build(0.0, 1.0)
        return self


class ShewhartSpec(_SpecBase):
    chart: Literal["shewhart"] = "shewhart"
    K: float = 3.0
    subgroup: int = 1
    rules: Literal["western_electric", "nelson"] | list[str] | None = None


class EwmaSpec(_SpecBase):
    chart: Literal["ewma"] = "ewma"
    lam: float = 0.2
    L: float = 3.0
    limits: Literal["exact", "asymptotic"] = "exact"
    fir: bool = False
    fir_f: float = 0.5
    sided: Literal["two", "upper"] = "two"


class CusumSpec(_SpecBase):
    chart: Literal["cusum"] = "cusum"
    k: float = 0.5
    h: float = 5.0
    head_start: float = 0.0
    reset: bool = False
    sided: Literal["two", "upper"] = "two"


ChartSpec = Annotated[Union[ShewhartSpec, EwmaSpec, CusumSpec], Field(discriminator="chart")]
"""A chart named by ``chart`` ("shewhart", "ewma", "cusum") with its parameters (pydantic)."""


def chart_from_spec(name: str, mu0: float, sigma: float, **params: Any) -> ControlChart:
    """Build the chart called ``name`` with the given parameters, e.g.
    ``chart_from_spec("ewma", 0.078, 0.0028, lam=0.2, L=3.0)``."""
    try:
        cls = CHARTS[name]
    except KeyError:
        raise ParameterError(f"chart must be one of {', '.join(map(repr, CHARTS))}, got {name!r}") from None
    try:
        return cls(mu0, sigma, **params)
    except TypeError as exc:  # an argument the chart does not take
        raise ParameterError(f"{name} chart: {exc}") from None
