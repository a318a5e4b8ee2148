"""Phase II: every configured chart of every feature, and the alarm transitions they make.

Each (feature, chart) pair is one control chart designed from the feature's baseline (mu0, sigma)
and one state, in or out of control. A window's feature values update every chart of their
feature; a chart that goes out of control raises an alarm, one that comes back clears it, and
nothing is said while it stays where it is (transitions only, never repeated).
"""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, ConfigDict

from diagnostics.baseline import Baseline
from diagnostics.charts import PlottedPoint, ChartSpec, ControlChart
from diagnostics.events import AlarmEvent, ChartEvent


class AlarmTransitionsState(BaseModel):
    """The charts' states and which are out of control, as ``[feature, chart, ...]`` rows."""

    model_config = ConfigDict(extra="forbid")

    charts: list[tuple[str, str, dict[str, Any]]] = []
    out: list[tuple[str, str, bool]] = []


class AlarmTransitions:
    """The charts of ``features`` x ``labels`` (the chart names of ``specs``, in order)."""

    def __init__(self, features: list[str], labels: list[str], specs: list[ChartSpec]):
        self._features = features
        self._labels = labels
        self._specs = specs
        self._charts: dict[tuple[str, str], ControlChart] = {}
        self._out: dict[tuple[str, str], bool] = {}

    def design(self, baseline: Baseline) -> dict[str, str]:
        """Every chart designed from ``baseline``, all in control; the features it has no baseline
        for, with the reason (they are not charted)."""
        self._charts, self._out = {}, {}
        missing = {}
        for name in self._features:
            if name not in baseline.features:
                missing[name] = "no baseline for this feature"
                continue
            fb = baseline.features[name]
            for label, spec in zip(self._labels, self._specs):
                self._charts[(name, label)] = spec.build(fb.mu0, fb.sigma)
                self._out[(name, label)] = False
        return missing

    def active(self) -> dict[tuple[str, str], bool]:
        """(feature, chart) -> whether that chart is out of control now."""
        return dict(self._out)

    def assume(self, raised: dict[tuple[str, str], bool]) -> None:
        """Take which charts are out of control as given: (feature, chart) -> out, as another
        monitor of the same stream last published its transitions (a takeover whose data since the
        last state was not all kept); the next transition is computed against it, so that none is
        repeated and none lost. Charts not here are ignored."""
        for key, out in raised.items():
            if key in self._out:
                self._out[key] = bool(out)

    def update(self, window_index: int, start: int, end: int, values: dict[str, float]) -> list:
        """The chart points and alarm transitions of one window's features (a value that is not
        finite is not charted)."""
        events: list = []
        out = self._out
        for name in self._features:
            value = values[name]
            if not math.isfinite(value):
                continue
            for label in self._labels:
                key = (name, label)
                chart = self._charts.get(key)
                if chart is None:
                    continue
                point = chart.update(value)
                if point is None:  # an X-bar subgroup still filling
                    continue
                events.append(ChartEvent(window_index, name, label, point))
                if point.out_of_control != out[key]:
                    events.append(self._transition(key, point, window_index, start, end))
        return events

    def _transition(self, key: tuple[str, str], point: PlottedPoint, index: int, start: int, end: int) -> AlarmEvent:
        """The alarm event of a chart that has just changed state; records the new state."""
        name, label = key
        self._out[key] = point.out_of_control
        side = "above" if point.statistic >= point.cl else "below"
        if point.out_of_control:
            transition, severity, direction = "raised", "alarm", point.direction or side
        else:
            transition, severity, direction = "cleared", "warning", side
        return AlarmEvent(index, start, end, name, label, transition, direction, point.statistic,
                          point.cl, point.ucl, point.lcl, severity)

    def state(self) -> AlarmTransitionsState:
        return AlarmTransitionsState.model_construct(
            charts=[(name, label, chart.state()) for (name, label), chart in self._charts.items()],
            out=[(name, label, out) for (name, label), out in self._out.items()],
        )

    def restore(self, state: AlarmTransitionsState) -> None:
        """Take the charts and their states from a saved :meth:`state`."""
        self._charts = {(n, lbl): ControlChart.from_state(s) for n, lbl, s in state.charts}
        self._out = {(n, lbl): bool(o) for n, lbl, o in state.out}
