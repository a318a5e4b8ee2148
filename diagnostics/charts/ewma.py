"""The EWMA chart with exact time-varying or asymptotic limits (paper Eq 16-19) and Steiner's
fast initial response."""

from __future__ import annotations

import math
from typing import Any

from diagnostics.charts.base import ControlChart, PlottedPoint, _choice, _finite, _number, _positive
from diagnostics.errors import ParameterError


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
