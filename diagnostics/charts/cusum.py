"""The tabular CUSUM (Montgomery ch. 9: K = k sigma, H = h sigma), with Lucas and Crosier's head
start and an optional reset after a signal."""

from __future__ import annotations

import math
from typing import Any

from diagnostics.charts.base import ControlChart, PlottedPoint, _choice, _finite, _number, _positive
from diagnostics.errors import ParameterError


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
