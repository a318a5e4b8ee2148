"""What every control chart shares: the plotted point, the parameter checks, ControlChart (its
parameters, its JSON state, the observation check)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

from diagnostics.errors import ObservationError, ParameterError, StateError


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
            from diagnostics.charts import CHARTS  # every chart, once the package is imported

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
