"""The ConditionMonitor: samples in, features, chart points and alarm transitions out.

The one streaming code path of gearmon: the monitor node, ``gearmon analyze`` and the study all feed
samples through :class:`ConditionMonitor`. It cuts the stream into windows (:mod:`diagnostics.windows`),
computes each window's features (:mod:`diagnostics.features`, and with a tach the synchronous gear
indicators of :mod:`diagnostics.indicators`), and

- phase I ("learning"): collects the features of the first ``learn_windows`` windows, then designs
  the :class:`~diagnostics.baseline.Baseline` (mu0, sigma per feature) and freezes it;
- phase II ("monitoring"): updates every configured chart of every feature and reports alarm
  *transitions* per (feature, chart): raised when the chart goes out of control, cleared when it
  comes back, never repeated while it stays out.

``push`` returns events (frozen dataclasses, below) in stream order. Bad data never raises: a chunk
with NaN/Inf samples, a wrong dtype or shape, a bad index or bad tach pulses is rejected whole, counted,
and reported as a :class:`RejectEvent`; its samples never enter a window (the next good chunk then
shows a gap, and the partial window is dropped). The node turns a RejectEvent into a sensor-fault
status. A feature that cannot be computed for a window (a synchronous feature without two tach
pulses) is NaN in the :class:`FeatureEvent` and is not charted.

``state()`` is the whole monitor as JSON-ready data (configuration, baseline, chart states, counters,
the partial window and the phase I data); ``ConditionMonitor.from_state`` restores it, and the
restored monitor continues exactly, to the bit.

Feature names: those of :data:`diagnostics.features.FEATURES` (time domain), of
:data:`diagnostics.indicators.GEAR_INDICATORS` (need the tach), and two per-tooth families, each
expanding into one feature per tooth, ``<family>.00`` .. ``<family>.<teeth-1>``, both linear in the
signal and measured against the healthy TSA of phase I:

- ``"tooth_residual"``: the change of each tooth sector along its own healthy shape
  (:func:`diagnostics.indicators.tooth_sector_projection`);
- ``"crack_signature"``: the matched filter for a given crack signature, moved to each tooth
  (:func:`diagnostics.signature.crack_signature_projection`): the least-squares crack fraction per
  tooth. The signature (the TSA change per unit crack fraction on the tooth meshing at the tach pulse,
  ``points_per_revolution`` values, e.g. from the model) is ``MonitorConfig.signature``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from diagnostics.baseline import Baseline, design_baseline
from diagnostics.charts import ChartPoint, ChartSpec, ControlChart, CusumSpec, EwmaSpec, ShewhartSpec
from diagnostics.errors import DiagnosticsError, ParameterError, StateError
from diagnostics.features import FEATURES
from diagnostics.indicators import GEAR_INDICATORS, na4, residual_variance, tooth_sector_projection
from diagnostics.sensor import SensorCheck, sensor_faults
from diagnostics.signature import crack_signature_projection
from diagnostics.synchronous import decompose, resample_revolutions, synchronous_average
from diagnostics.tachless import TachlessTracker
from diagnostics.windows import INDEX_LIMIT, Gap, Windower, discontinuity
from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ, PAPER_TEETH, PAPER_WINDOW, Geometry, window_samples

TOOTH_RESIDUAL = "tooth_residual"
CRACK_SIGNATURE = "crack_signature"
TOOTH_FEATURES = (TOOTH_RESIDUAL, CRACK_SIGNATURE)
STATE_VERSION = 1


class MonitorConfig(BaseModel):
    """What the monitor computes and charts. JSON/TOML friendly; validated on construction."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    window: int = Field(PAPER_WINDOW, ge=2, description="Window length in samples (the paper's 2800 = 2 revolutions at 22 Hz, 30.8 kHz).")
    revolutions: float | None = Field(
        None, gt=0, description="Window length in shaft revolutions instead, rounded to whole samples "
        "(with samples_per_revolution)."
    )
    samples_per_revolution: float | None = Field(
        None, gt=0, description="Samples per revolution, for `revolutions` (default sample_rate / shaft_hz)."
    )
    sample_rate: float = Field(PAPER_SAMPLE_RATE, gt=0, description="Samples per second (Hz) of the stream.")
    shaft_hz: float = Field(PAPER_SHAFT_HZ, gt=0, description="Nominal pinion speed (Hz).")
    features: list[str] = Field(default_factory=lambda: ["std"], min_length=1)
    charts: list[ChartSpec] = Field(
        default_factory=lambda: [ShewhartSpec(K=3.0), EwmaSpec(lam=0.2, L=3.0, limits="exact"), CusumSpec(k=0.5, h=5.0)],
        min_length=1,
    )
    learn_windows: int = Field(30, ge=2, description="Phase I: windows whose features design the baseline.")
    sigma_estimator: Literal["sd", "moving-range"] = "sd"
    teeth: int = Field(PAPER_TEETH, ge=1, description="Pinion teeth: mesh order of the synchronous signals.")
    points_per_revolution: int = Field(
        None, ge=8, validate_default=False,
        description="Angle-domain points per revolution (default: the multiple of teeth nearest the "
        "samples per revolution, 1400 at the paper's rig).",
    )
    tsa_revolutions: int | None = Field(
        None, ge=1, description="TSA over the last R revolutions (None: the window's own revolutions)."
    )
    signature: list[float] | None = Field(
        None,
        description="crack_signature: the TSA change per unit crack on the tooth at the tach pulse "
        "(points_per_revolution values).",
    )
    tach: Literal["auto", "channel", "derived", "none"] = Field(
        "auto", description="Where the synchronous features' revolutions come from: 'channel' the tach "
        "pulses pushed with the samples, 'derived' the shaft angle demodulated from a mesh harmonic of the "
        "signal (diagnostics.tachless, from teeth and shaft_hz), 'auto' the channel when the stream has one "
        "(pulses pushed with its first chunk, even none), else derived; 'none' no tach at all.",
    )
    tach_harmonic: int | None = Field(
        None, ge=1, description="Derived tach: the mesh harmonic whose phase is followed (None: at each lock the "
        "strongest of the first five, by order^2 x SNR).")
    tach_bandwidth: float | None = Field(
        None, gt=0, description="Derived tach: Hz of the phase demodulation (default shaft_hz / 2).")
    tach_speed_range: float | None = Field(
        None, gt=0, lt=1, description="Derived tach: the search for the harmonic covers shaft_hz x (1 +- this) "
        "(default 0.25 for the first harmonic, 0.8 / (2 harmonic + 1) above).")
    shaft_orders: int = Field(1, ge=0, description="Low shaft orders removed from the residual signal.")
    sidebands: int = Field(1, ge=0, description="Sideband orders around each mesh harmonic removed from the difference signal.")
    sensor: SensorCheck = Field(
        default_factory=SensorCheck,
        description="Sensor-fault checks of every window (diagnostics.sensor): a faulty window is neither learned nor charted.",
    )

    @model_validator(mode="before")
    @classmethod
    def _derived_sizes(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        fs = float(data.get("sample_rate", PAPER_SAMPLE_RATE))
        shaft = float(data.get("shaft_hz", PAPER_SHAFT_HZ))
        if fs > 0 and shaft > 0:
            if data.get("revolutions") is not None:
                spr = data.get("samples_per_revolution")
                spr = fs / shaft if spr is None else float(spr)
                # Whole samples: a rate that is no integer multiple of the speed rounds (schemas/geometry.py).
                data = dict(data, window=window_samples(float(data["revolutions"]), spr, 1.0))
            if data.get("points_per_revolution") is None:
                teeth = int(data.get("teeth", PAPER_TEETH))
                if teeth >= 1:
                    data = dict(data, points_per_revolution=default_points_per_revolution(fs / shaft, teeth))
        return data

    @field_validator("features")
    @classmethod
    def _known_features(cls, names: list[str]) -> list[str]:
        known = [*FEATURES, *GEAR_INDICATORS, *TOOTH_FEATURES]
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f"unknown feature(s) {unknown}; known: {', '.join(known)}")
        if len(set(names)) != len(names):
            raise ValueError(f"features are listed twice: {names}")
        return names

    @model_validator(mode="after")
    def _synchronous_parameters(self):
        if not 0 <= self.sidebands < self.teeth / 2:
            raise ValueError(f"sidebands must be in 0..{(self.teeth - 1) // 2} for {self.teeth} teeth")
        if self.teeth > self.points_per_revolution // 2:
            raise ValueError("points_per_revolution must be at least twice teeth")
        if self.tach == "none" and self.synchronous:
            raise ValueError("tach 'none' leaves the synchronous features without revolutions: "
                             "use tach auto, channel or derived")
        if self.synchronous and self.tach in ("auto", "derived"):
            self.tachless_tracker()  # the derived tach must be possible for this geometry
        tooth = [n for n in self.features if n in TOOTH_FEATURES]
        if tooth and self.points_per_revolution % self.teeth:
            raise ValueError(f"{tooth[0]} needs points_per_revolution to be a multiple of teeth")
        if CRACK_SIGNATURE in self.features:
            g = None if self.signature is None else np.asarray(self.signature, dtype=np.float64)
            if g is None or g.shape != (self.points_per_revolution,):
                raise ValueError(
                    f"crack_signature needs a signature of points_per_revolution = {self.points_per_revolution} values"
                )
            if not np.all(np.isfinite(g)) or not np.any(g):
                raise ValueError("signature must be finite and not all zero")
        return self

    @property
    def geometry(self) -> Geometry:
        """The stream geometry this monitor is configured for (a baseline records it)."""
        return Geometry(sample_rate=self.sample_rate, teeth=self.teeth, shaft_hz=self.shaft_hz, window=self.window)

    def tachless_tracker(self):
        """A new :class:`~diagnostics.tachless.TachlessTracker` for this geometry (the derived tach)."""
        return TachlessTracker(self.sample_rate, self.teeth, self.shaft_hz, harmonic=self.tach_harmonic,
                               bandwidth=self.tach_bandwidth, speed_range=self.tach_speed_range)

    @property
    def synchronous(self) -> bool:
        """Whether any feature needs the tach."""
        return any(n in GEAR_INDICATORS or n in TOOTH_FEATURES for n in self.features)

    @property
    def feature_names(self) -> list[str]:
        """The charted feature names, with the per-tooth families expanded per tooth."""
        names = []
        for n in self.features:
            names += tooth_feature_names(n, self.teeth) if n in TOOTH_FEATURES else [n]
        return names

    @property
    def chart_labels(self) -> list[str]:
        """A name per configured chart: its kind, numbered from the second of a kind ("ewma", "ewma_2")."""
        labels, seen = [], {}
        for spec in self.charts:
            seen[spec.chart] = seen.get(spec.chart, 0) + 1
            labels.append(spec.chart if seen[spec.chart] == 1 else f"{spec.chart}_{seen[spec.chart]}")
        return labels


def default_points_per_revolution(samples_per_revolution: float, teeth: int) -> int:
    """Angle-domain points per revolution: the multiple of ``teeth`` nearest the samples per
    revolution (no coarser than the time sampling), at least 8 and twice the teeth."""
    points = teeth * max(1, round(samples_per_revolution / teeth))
    while points < max(8, 2 * teeth):
        points += teeth
    return points


def tooth_feature_names(family: str, teeth: int) -> list[str]:
    """``<family>.00`` .. ``<family>.<teeth-1>``: the feature names of a per-tooth family."""
    width = max(2, len(str(teeth - 1)))
    return [f"{family}.{j:0{width}d}" for j in range(teeth)]


# ----------------------------------------------------------------------------------------------
# Events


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
    point: ChartPoint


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

# Every count of the stream, kept here once (the monitor node publishes them in its status):
# chunks and samples accepted; windows; discontinuities by kind ("gaps" lose "missed_samples",
# "restarts", "jumps") and the samples of partial windows they dropped; chunks refused
# ("rejected", by reason "rejected_<reason>", "stale" among them) and their samples; alarms raised;
# tach pulses too late for their window; windows of a faulty sensor.
_COUNTERS = (
    "chunks", "samples", "windows", "gaps", "missed_samples", "restarts", "jumps", "dropped_samples", "rejected",
    "rejected_samples", "rejected_non_finite", "rejected_index", "rejected_stale", "rejected_tach", "stale", "alarms",
    "late_pulses", "sensor_fault_windows",
)


def _check_chunk(first_index: Any, samples: Any, tach_indices: Any) -> tuple[str, str] | None:
    """The reason and detail for refusing a chunk, or None when it is good."""
    if isinstance(first_index, bool) or not isinstance(first_index, (int, np.integer)) or first_index < 0:
        return "index", f"first_index must be a non-negative integer, got {first_index!r}"
    if int(first_index) + _length(samples) > INDEX_LIMIT:
        return "index", f"the chunk at index {first_index} ends past the largest sample index {INDEX_LIMIT}"
    if not isinstance(samples, np.ndarray):
        try:
            samples = np.asarray(samples)
        except (TypeError, ValueError) as exc:
            return "dtype", f"samples are not an array: {exc}"
    if samples.ndim != 1:
        return "shape", f"samples must be one-dimensional, got shape {samples.shape}"
    if samples.dtype.kind not in "fiu":
        return "dtype", f"samples must be real numbers, got dtype {samples.dtype}"
    if samples.dtype.kind == "f" and not np.isfinite(samples).all():
        bad = np.flatnonzero(~np.isfinite(samples))
        return "non-finite", (f"non-finite samples in the chunk at index {first_index} ({len(bad)}, the first at "
                              f"index {int(first_index) + int(bad[0])})")
    if tach_indices is not None:
        t = np.asarray(tach_indices)
        if t.size and (t.ndim != 1 or t.dtype.kind not in "iu" or np.any(t < 0) or np.any(t > INDEX_LIMIT)):
            return "tach", "tach_indices must be a one-dimensional array of non-negative integer sample indices"
    return None


class ConditionMonitor:
    """The streaming core (see the module docstring).

    ``baseline``: a frozen baseline to monitor with from the start (phase II at once); None learns it
    from the first ``config.learn_windows`` windows. A baseline of another geometry than
    ``config.geometry`` is refused (:class:`~diagnostics.errors.GeometryError`). ``reference_tsa``: the healthy TSA for the
    per-tooth features when a baseline is given (learned in phase I otherwise).
    """

    def __init__(
        self,
        config: MonitorConfig | None = None,
        baseline: Baseline | None = None,
        reference_tsa: np.ndarray | None = None,
    ):
        self.config = config if config is not None else MonitorConfig()
        self._windower = Windower(self.config.window)
        # Accepted chunks (start, float64 samples, tach or None) that cannot complete a window yet:
        # they are windowed together once they can (see _queue), one push per window instead of one
        # per chunk, with no delay (nothing comes out of the windows before one completes).
        self._queued: list[tuple[int, np.ndarray, np.ndarray | None]] = []
        self._queued_samples = 0
        self._names = self.config.feature_names
        self._labels = self.config.chart_labels
        self._synchronous = self.config.synchronous
        self.counters: dict[str, int] = dict.fromkeys(_COUNTERS, 0)
        # Where the revolutions come from: config.tach, "auto" until the first chunk decides it.
        self.tach_source: str = self.config.tach if self._synchronous else "none"
        self._tracker: TachlessTracker | None = None
        self._learning: dict[str, list[float]] = {n: [] for n in self._names}
        self._learn_count = 0
        self._learn_tsas: list[np.ndarray] = []
        self._reference = None if reference_tsa is None else np.asarray(reference_tsa, dtype=np.float64).copy()
        if self._reference is not None and self._reference.shape != (self.config.points_per_revolution,):
            raise ParameterError(
                f"reference_tsa must have points_per_revolution = {self.config.points_per_revolution} points"
            )
        self._tooth = [n for n in self.config.features if n in TOOTH_FEATURES]
        signature = self.config.signature
        self._signature = None if signature is None else np.asarray(signature, dtype=np.float64)
        self._revolutions: deque[np.ndarray] = deque(maxlen=self.config.tsa_revolutions)
        # The last window (start, samples, pulses), for revolutions across its end, and where the
        # last revolution used started (see _window_revolutions).
        self._previous: tuple[int, np.ndarray, np.ndarray] | None = None
        self._last_revolution = -math.inf
        self._residual_variance = [0.0, 0]  # running sum and count, for NA4's denominator
        # Window indices that missing data skipped: after a forward gap the index goes on as if the
        # missing samples had made windows, so an index never repeats, even for a monitor restored
        # from a state saved before windows it had already numbered (see push).
        self._skipped = 0
        self._charts: dict[tuple[str, str], ControlChart] = {}
        self._out: dict[tuple[str, str], bool] = {}
        self.missing: dict[str, str] = {}
        self.baseline: Baseline | None = None
        if baseline is not None:
            baseline.check_geometry(self.config.geometry)
            self._freeze(baseline)

    # -- public state ---------------------------------------------------------------------------

    @property
    def phase(self) -> str:
        """"learning" (phase I, no charts) until the baseline is frozen, then "monitoring"."""
        return "learning" if self.baseline is None else "monitoring"

    @property
    def feature_names(self) -> list[str]:
        return list(self._names)

    @property
    def reference_tsa(self) -> np.ndarray | None:
        """The healthy TSA the per-tooth features are measured against (None until known)."""
        return None if self._reference is None else self._reference.copy()

    @property
    def next_index(self) -> int | None:
        """The sample index the stream is expected to continue with (None before the first push)."""
        if self._queued:
            start, x, _ = self._queued[-1]
            return start + len(x)
        if self._tracker is not None and self._tracker.next_index is not None:
            return self._tracker.next_index
        return self._windower.next_index

    @property
    def unwindowed(self) -> int:
        """Samples accepted that are in no window yet: the partial window, and what the derived
        tach still holds. A window can complete only once ``config.window - unwindowed`` more come."""
        held = 0 if self._tracker is None else self._tracker.held
        return self._queued_samples + held + self._windower.pending

    @property
    def tracker(self) -> TachlessTracker | None:
        """The derived tach (None unless the revolutions come from the signal itself)."""
        return self._tracker

    def fresh(self) -> ConditionMonitor:
        """A monitor with this one's configuration, baseline and reference TSA, at the start of a
        new stream: no windows yet, charts at their first point (e.g. to replay a recording with the
        design a live monitor learned). In phase I, it starts phase I again."""
        return ConditionMonitor(self.config, self.baseline, self._reference if self.baseline is not None else None)

    def alarms_active(self) -> dict[tuple[str, str], bool]:
        """(feature, chart) -> whether that chart is out of control now."""
        return dict(self._out)

    # -- streaming ------------------------------------------------------------------------------

    def push(self, first_index: int, samples: np.ndarray, tach_indices: np.ndarray | None = None) -> list[Event]:
        """Feed the chunk whose first sample has index ``first_index``; return the events it causes.

        The chunk is checked at once (refused whole with a :class:`RejectEvent`, or taken, a
        discontinuity of the index reported with a :class:`GapEvent`); the events of a window come
        with the chunk that completes it, whatever the chunking."""
        refused = _check_chunk(first_index, samples, tach_indices)
        n = _length(samples)
        if refused is None:
            first = int(first_index)
            expected = self.next_index
            kind = "none" if expected is None else discontinuity(expected, first)
            if kind == "late":
                self.counters["stale"] += 1
                refused = "stale", f"stale chunk at index {first}, expected {expected}"
        if refused is not None:
            self.counters["rejected"] += 1
            self.counters["rejected_samples"] += n
            key = "rejected_" + refused[0].replace("-", "_")
            self.counters[key] = self.counters.get(key, 0) + 1
            return [RejectEvent(first_index, n, *refused)]
        if n == 0:
            return []
        self.counters["chunks"] += 1
        self.counters["samples"] += n
        tach = None if tach_indices is None else np.asarray(tach_indices, dtype=np.int64)
        if self.tach_source == "auto":  # a stream that comes with a tach channel uses it
            self.tach_source = "channel" if tach is not None else "derived"
        if self.tach_source != "channel":
            tach = None
        events: list[Event] = []
        if kind != "none":
            events += self._discontinuity(expected, first, kind)
        x = np.asarray(samples, dtype=np.float64)
        if self.unwindowed + n < self.config.window:
            # Kept until it can complete a window: a copy, unless the conversion made one.
            self._queued.append((first, x.copy() if x is samples else x, tach))
            self._queued_samples += n
            return events
        self._queued.append((first, x, tach))
        events += self._release()
        return events

    def _discontinuity(self, expected: int, first: int, kind: str) -> list[Event]:
        """The stream does not go on at ``expected`` but at ``first``: what is held is windowed up
        to the break, the partial window dropped (and counted), the break reported."""
        events = self._release()
        if self._tracker is not None:
            for segment in self._tracker.flush():
                events += self._cut(segment.first_index, segment.samples, segment.pulses)
        dropped = self._windower.pending
        self.counters[{"gap": "gaps", "restart": "restarts", "jump": "jumps"}[kind]] += 1
        if kind == "gap":
            self.counters["missed_samples"] += first - expected
        self.counters["dropped_samples"] += dropped
        events.append(GapEvent(expected, first, dropped, kind))
        return events

    def _release(self) -> list[Event]:
        """Window the queued chunks (contiguous: a break releases them first), as one push."""
        if not self._queued:
            return []
        queued, self._queued, self._queued_samples = self._queued, [], 0
        first = queued[0][0]
        if len(queued) == 1:
            x, tach = queued[0][1], queued[0][2]
        else:
            x = np.concatenate([q[1] for q in queued])
            pulses = [q[2] for q in queued if q[2] is not None]
            tach = None if not pulses else pulses[0] if len(pulses) == 1 else np.concatenate(pulses)
        if self.tach_source == "derived":
            if self._tracker is None:
                self._tracker = self.config.tachless_tracker()
            events: list[Event] = []
            for segment in self._tracker.push(first, x):
                events += self._cut(segment.first_index, segment.samples, segment.pulses)
            return events
        return self._cut(first, x, tach)

    def finish(self) -> list[Event]:
        """The stream has ended (a file's end, a source that stopped): what is queued is windowed,
        and the samples the derived tach still holds go into windows, with the angles it has (the
        last ones without). The stream may go on afterwards: the tach is searched for again."""
        events = self._release()
        if self._tracker is None:
            return events
        for segment in self._tracker.flush():
            events += self._cut(segment.first_index, segment.samples, segment.pulses)
        return events

    def _cut(self, first_index: int, x: np.ndarray, tach: np.ndarray | None) -> list[Event]:
        """Samples (with their tach pulses) into windows, and each window's events."""
        events: list[Event] = []
        # Extreme but finite data (a stuck sensor, a saturated one) may give inf or NaN features:
        # they are reported as such and not charted, without a warning per window.
        with np.errstate(all="ignore"):
            for item in self._windower.push(first_index, x, tach):
                if isinstance(item, Gap):
                    # Reported and counted by push; a forward gap numbers the windows on as if the
                    # missing samples had made windows: the whole windows that would have fitted
                    # from the dropped window's start.
                    if discontinuity(item.expected_index, item.got_index) == "gap":
                        self._skipped += (item.got_index - (item.expected_index - item.dropped)) // self.config.window
                else:
                    events += self._window(item)
        self.counters["late_pulses"] = self._windower.late_pulses
        return events

    def _window(self, window) -> list[Event]:
        self.counters["windows"] += 1
        window = replace(window, index=window.index + self._skipped) if self._skipped else window
        end = window.end_sample
        faults = sensor_faults(window.samples, self.config.sensor)
        if faults:
            # Not a measurement of the machine: no features, nothing learned or charted, and no
            # revolution of it joins the synchronous average.
            self.counters["sensor_fault_windows"] += 1
            self._previous, self._last_revolution = None, -math.inf
            nan = dict.fromkeys(self._names, float("nan"))
            return [SensorFaultEvent(window.index, window.start_sample, end, faults),
                    FeatureEvent(window.index, window.start_sample, end, nan, self.phase)]
        values = self._features(window)
        events: list[Event] = [FeatureEvent(window.index, window.start_sample, end, values, self.phase)]
        if self.baseline is None:
            self._learn(values)
            if self._learn_count >= self.config.learn_windows:
                events.append(self._design(window.index))
            return events
        out = self._out
        for name in self._names:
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
                events.append(ChartEvent(window.index, name, label, point))
                if point.out_of_control != out[key]:
                    events.append(self._transition(key, point, window.index, window.start_sample, end))
        return events

    def _transition(self, key, point: ChartPoint, index, start, end) -> AlarmEvent:
        """The alarm event of a chart that has just changed state; records the new state."""
        name, label = key
        self._out[key] = point.out_of_control
        side = "above" if point.statistic >= point.cl else "below"
        if point.out_of_control:
            self.counters["alarms"] += 1
            transition, severity, direction = "raised", "alarm", point.direction or side
        else:
            transition, severity, direction = "cleared", "warning", side
        return AlarmEvent(index, start, end, name, label, transition, direction, point.statistic,
                          point.cl, point.ucl, point.lcl, severity)

    # -- features -------------------------------------------------------------------------------

    def _features(self, window) -> dict[str, float]:
        cfg = self.config
        values: dict[str, float] = {}
        x = window.samples
        for name in cfg.features:
            if name in FEATURES:
                values[name] = FEATURES[name](x)
        if self._synchronous:
            values.update(self._synchronous_features(window))
        return {n: values[n] for n in self._names}

    def _synchronous_features(self, window) -> dict[str, float]:
        cfg = self.config
        nan = float("nan")
        revolutions = self._window_revolutions(window)
        if cfg.tsa_revolutions is not None:
            self._revolutions.extend(revolutions)
            revolutions = np.array(self._revolutions).reshape(-1, cfg.points_per_revolution)
        wanted = [n for n in cfg.features if n in GEAR_INDICATORS]
        values = {n: nan for n in wanted}
        for family in self._tooth:
            values.update(dict.fromkeys(tooth_feature_names(family, cfg.teeth), nan))
        if len(revolutions) == 0:
            return values
        tsa = synchronous_average(revolutions)
        signals = decompose(tsa, cfg.teeth, cfg.shaft_orders, cfg.sidebands)
        if "na4" in wanted:
            variance = residual_variance(signals)
            if math.isfinite(variance):  # an overflowing window must not poison the run's average
                self._residual_variance[0] += variance
                self._residual_variance[1] += 1
        for name in wanted:
            if name == "na4":
                total, count = self._residual_variance
                values[name] = na4(signals, total / count) if count else float("nan")
            else:
                values[name] = GEAR_INDICATORS[name](signals)
        if self._tooth:
            if self.baseline is None:
                self._learn_tsas.append(tsa)
            elif self._reference is not None:
                values.update(self._tooth_values(tsa, self._reference))
        return values

    def _window_revolutions(self, window) -> np.ndarray:
        """The angle-domain revolutions that end in this window, each revolution used once.

        The window is resampled together with the previous one when the stream ran on without a gap,
        so that a revolution crossing the boundary is not lost (at a speed where a window holds
        fewer than two revolutions, it may hold no whole one); a revolution belongs to the window it
        ends in. A revolution counts as new when it starts more than half a revolution after the last
        one used.
        """
        points = self.config.points_per_revolution
        previous = self._previous
        if previous is not None and previous[0] + len(previous[1]) == window.start_sample:
            # Only the part of the previous window after the start of the last revolution used can
            # hold a revolution not yet used.
            used = self._last_revolution
            skip = 0 if math.isinf(used) else min(max(math.floor(used) + 1 - previous[0], 0), len(previous[1]))
            start, samples = previous[0] + skip, np.concatenate([previous[1][skip:], window.samples])
            pulses = np.union1d(previous[2], window.pulses)
        else:
            start, samples, pulses = window.start_sample, window.samples, window.pulses
            self._last_revolution = -math.inf
        self._previous = (window.start_sample, window.samples, window.pulses)
        rows, starts = resample_revolutions(samples, start, pulses, points)
        if len(rows) == 0:
            return rows
        new = starts > self._last_revolution + 0.5 * float(np.min(np.diff(np.unique(pulses))))
        rows, starts = rows[new], starts[new]
        if len(rows):
            self._last_revolution = float(starts[-1])
        return rows

    def _tooth_values(self, tsa: np.ndarray, reference: np.ndarray) -> dict[str, float]:
        """The per-tooth features of one TSA against a healthy reference TSA."""
        teeth = self.config.teeth
        values = {}
        for family in self._tooth:
            if family == TOOTH_RESIDUAL:
                p = tooth_sector_projection(tsa, reference, teeth)
            else:
                p = crack_signature_projection(tsa, reference, self._signature, teeth)
            values.update(zip(tooth_feature_names(family, teeth), p.tolist()))
        return values

    # -- phase I --------------------------------------------------------------------------------

    def _learn(self, values: dict[str, float], count: bool = True) -> None:
        self._learn_count += count
        for name, value in values.items():
            if math.isfinite(value):
                self._learning[name].append(value)

    def _tooth_learning(self) -> None:
        """Phase I values of the per-tooth features, each window against the mean TSA of the others.

        Leave-one-out keeps a window out of its own reference, so the phase I spread matches what a
        new window shows in phase II instead of shrinking by (n - 1) / n. The reference for phase II
        is the mean TSA of all phase I windows.
        """
        stack = np.array(self._learn_tsas).reshape(-1, self.config.points_per_revolution)
        self._learn_tsas = []
        if len(stack) < 2:
            return
        given = self._reference is not None  # a reference passed in is used as it is
        total = stack.sum(axis=0)
        if not given:
            self._reference = total / len(stack)
        for tsa in stack:
            reference = self._reference if given else (total - tsa) / (len(stack) - 1)
            self._learn(self._tooth_values(tsa, reference), count=False)

    def _design(self, window_index: int) -> BaselineEvent:
        if self._tooth:
            self._tooth_learning()
        designed, missing = {}, {}
        for name in self._names:
            try:
                designed[name] = design_baseline(
                    self._learning[name], feature=name, estimator=self.config.sigma_estimator
                )[name]
            except DiagnosticsError as exc:
                missing[name] = str(exc)
        self._learning = {n: [] for n in self._names}
        baseline = Baseline(features=designed, geometry=self.config.geometry) if designed else None
        if baseline is None:  # nothing could be designed: learn again from the next windows
            self._learn_count = 0
            return BaselineEvent(window_index, None, missing)
        self._freeze(baseline)
        self.missing = missing
        return BaselineEvent(window_index, baseline, missing)

    def _freeze(self, baseline: Baseline) -> None:
        self.baseline = baseline
        self._charts = {}
        for name in self._names:
            if name not in baseline.features:
                self.missing.setdefault(name, "no baseline for this feature")
                continue
            fb = baseline.features[name]
            for label, spec in zip(self._labels, self.config.charts):
                self._charts[(name, label)] = spec.build(fb.mu0, fb.sigma)
                self._out[(name, label)] = False

    # -- state ----------------------------------------------------------------------------------

    def state(self) -> dict:
        """The whole monitor as JSON-ready data; :meth:`from_state` continues from it exactly."""
        # Queued chunks join the partial window: they cannot complete one (see push), so no event
        # comes out, and the saved state is the same whatever the chunking.
        self._release()
        return {
            "version": STATE_VERSION,
            "config": self.config.model_dump(mode="json"),
            "baseline": None if self.baseline is None else self.baseline.model_dump(mode="json"),
            "windower": self._windower.state(),
            "counters": dict(self.counters),
            "learning": {n: list(v) for n, v in self._learning.items()},
            "learn_count": self._learn_count,
            "learn_tsas": [t.tolist() for t in self._learn_tsas],
            "reference": None if self._reference is None else self._reference.tolist(),
            "revolutions": [r.tolist() for r in self._revolutions],
            "previous": None
            if self._previous is None
            else [self._previous[0], self._previous[1].tolist(), self._previous[2].tolist()],
            "last_revolution": None if math.isinf(self._last_revolution) else self._last_revolution,
            "residual_variance": list(self._residual_variance),
            "skipped_windows": self._skipped,
            "charts": [[name, label, chart.state()] for (name, label), chart in self._charts.items()],
            "out": [[name, label, out] for (name, label), out in self._out.items()],
            "missing": dict(self.missing),
            "tach_source": self.tach_source,
            "tracker": None if self._tracker is None else self._tracker.state(),
        }

    @classmethod
    def from_state(cls, state: dict) -> ConditionMonitor:
        """Restore a monitor saved with :meth:`state`."""
        try:
            if state["version"] != STATE_VERSION:
                raise StateError(f"monitor state version {state['version']!r}, expected {STATE_VERSION}")
            config = MonitorConfig.model_validate(state["config"])
            monitor = cls(config)
            if state["baseline"] is not None:
                monitor.baseline = Baseline.model_validate(state["baseline"])
            monitor._windower = Windower.from_state(state["windower"])
            monitor.counters = {**dict.fromkeys(_COUNTERS, 0), **{k: int(v) for k, v in state["counters"].items()}}
            monitor._learning = {n: [float(v) for v in vs] for n, vs in state["learning"].items()}
            monitor._learn_count = int(state["learn_count"])
            monitor._learn_tsas = [np.asarray(t, dtype=np.float64) for t in state["learn_tsas"]]
            if state["reference"] is not None:
                monitor._reference = np.asarray(state["reference"], dtype=np.float64)
            monitor._revolutions.extend(np.asarray(r, dtype=np.float64) for r in state["revolutions"])
            if state["previous"] is not None:
                start, samples, pulses = state["previous"]
                monitor._previous = (int(start), np.asarray(samples, dtype=np.float64), np.asarray(pulses, dtype=np.int64))
            if state["last_revolution"] is not None:
                monitor._last_revolution = float(state["last_revolution"])
            monitor._residual_variance = [float(state["residual_variance"][0]), int(state["residual_variance"][1])]
            monitor._skipped = int(state.get("skipped_windows", 0))
            monitor._charts = {(n, lbl): ControlChart.from_state(s) for n, lbl, s in state["charts"]}
            monitor._out = {(n, lbl): bool(o) for n, lbl, o in state["out"]}
            monitor.missing = dict(state["missing"])
            monitor.tach_source = state.get("tach_source", monitor.tach_source)  # absent before the derived tach
            if state.get("tracker") is not None:
                monitor._tracker = TachlessTracker.from_state(state["tracker"])
        except (KeyError, TypeError, IndexError) as exc:
            raise StateError(f"not a ConditionMonitor state (missing or bad {exc})") from exc
        return monitor


def _length(samples: Any) -> int:
    """Number of samples in a chunk, as far as it can be told (for the rejection counters)."""
    if isinstance(samples, np.ndarray):
        return int(samples.size)
    try:
        return len(samples)
    except TypeError:
        return 0
