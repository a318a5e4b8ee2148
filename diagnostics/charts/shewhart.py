"""The Shewhart chart: individuals or X-bar (paper Eq 13-15), with the Western Electric and Nelson
run rules (Montgomery sec. 5.3.6; Nelson 1984)."""

from __future__ import annotations

import math
from collections import deque
from typing import Any

from diagnostics.charts.base import ControlChart, PlottedPoint, _finite, _positive
from diagnostics.errors import ParameterError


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
