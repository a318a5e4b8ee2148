"""The events of the ConditionMonitor (frozen dataclasses), in stream order.

Per window: a SensorFaultEvent first when the window is no measurement of the machine, then its
FeatureEvent, then (phase II) a ChartEvent per feature and chart and an AlarmEvent per transition;
a BaselineEvent when phase I ends. Per chunk: a RejectEvent when it is refused whole, a GapEvent
when it breaks the stream.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from diagnostics.baseline import Baseline
from diagnostics.charts import PlottedPoint


@dataclass(frozen=True)
class FeatureEvent:
    """The features of one window (NaN: not computable for this window)."""

    window_index: int
    start_sample: int
    end_sample: int
    values: dict[str, float]
    phase: str = "monitoring"


@dataclass(frozen=True)
class ChartEvent:
    """One chart point of one feature (phase II)."""

    window_index: int
    feature: str
    chart: str
    point: PlottedPoint


@dataclass(frozen=True)
class AlarmEvent:
    """A chart of a feature going out of control (raised) or coming back (cleared).

    ``direction``: the side of the limits (raised) or of the centre line (cleared) the statistic is
    on; ``severity`` "alarm" when raised, "warning" when cleared (the wire format's convention).
    """

    window_index: int
    start_sample: int
    end_sample: int
    feature: str
    chart: str
    transition: Literal["raised", "cleared"]
    direction: Literal["above", "below"]
    statistic: float
    cl: float
    ucl: float
    lcl: float | None
    severity: Literal["alarm", "warning"]


@dataclass(frozen=True)
class GapEvent:
    """A discontinuity of the sample index; the partial window (``dropped`` samples) was discarded.

    ``kind`` (:func:`diagnostics.windows.discontinuity`): "gap" (samples were lost, counted in
    ``missed_samples``), "restart" (the stream started again at 0) or "jump" (a new stream, the
    index too far from the last for a gap). A chunk that is already past ("late") is refused instead
    (a :class:`RejectEvent`, reason "stale")."""

    expected_index: int
    got_index: int
    dropped: int = 0
    kind: Literal["gap", "restart", "jump"] = "gap"


@dataclass(frozen=True)
class SensorFaultEvent:
    """A window whose samples no working sensor makes (diagnostics.sensor): a flat line, clipping,
    spikes. It comes just before the window's FeatureEvent, whose values are then all NaN: the
    window is neither learned in phase I nor charted."""

    window_index: int
    start_sample: int
    end_sample: int
    faults: tuple[str, ...]


@dataclass(frozen=True)
class BaselineEvent:
    """Phase I is over: the baseline is designed and frozen. ``missing``: features left without one
    (not charted), with the reason."""

    window_index: int
    baseline: Baseline | None  # None: no feature could be designed; phase I starts again
    missing: dict[str, str] = field(default_factory=dict)


@dataclass(frozen=True)
class RejectEvent:
    """A chunk refused whole; ``reason`` is one of "shape", "dtype", "non-finite", "index", "tach",
    "stale" (a duplicate or a late chunk: its samples are already past); ``detail`` says why in a
    sentence."""

    first_index: Any
    samples: int
    reason: str
    detail: str


Event = FeatureEvent | ChartEvent | AlarmEvent | GapEvent | BaselineEvent | RejectEvent | SensorFaultEvent
