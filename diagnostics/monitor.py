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

``push`` returns events (:mod:`diagnostics.events`) in stream order. Bad data never raises: a chunk
with NaN/Inf samples, a wrong dtype or shape, a bad index or bad tach pulses is rejected whole, counted,
and reported as a :class:`RejectEvent`; its samples never enter a window (the next good chunk then
shows a gap, and the partial window is dropped). The node turns a RejectEvent into a sensor-fault
status. A feature that cannot be computed for a window (a synchronous feature without two tach
pulses) is NaN in the :class:`FeatureEvent` and is not charted.

``state()`` is the whole monitor as JSON-ready data (configuration, baseline, chart states, counters,
the partial window and the phase I data); ``ConditionMonitor.from_state`` restores it, and the
restored monitor continues exactly, to the bit.

The parts, each a module with its own typed state: the configuration (:mod:`diagnostics.monitor_config`),
the events (:mod:`diagnostics.events`), phase I (:mod:`diagnostics.phase_one`), revolution tracking and
NA4's running variance (:mod:`diagnostics.revolutions`), the charts and their alarm transitions
(:mod:`diagnostics.alarm_transitions`); the monitor's whole state is one model,
:class:`ConditionMonitorState`.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from diagnostics.alarm_transitions import AlarmTransitions, AlarmTransitionsState
from diagnostics.baseline import Baseline
from diagnostics.errors import ParameterError, StateError
from diagnostics.events import (
    AlarmEvent, BaselineEvent, ChartEvent, Event, FeatureEvent, GapEvent, RejectEvent, SensorFaultEvent,
)
from diagnostics.features import FEATURES
from diagnostics.indicators import GEAR_INDICATORS, na4, residual_variance, tooth_sector_projection
from diagnostics.monitor_config import (
    CRACK_SIGNATURE, TOOTH_FEATURES, TOOTH_RESIDUAL, MonitorConfig, default_points_per_revolution, tooth_feature_names,
)
from diagnostics.phase_one import PhaseOne, PhaseOneState
from diagnostics.revolutions import ResidualVariance, RevolutionsState, RevolutionTracker
from diagnostics.sensor import sensor_faults
from diagnostics.signature import crack_signature_projection
from diagnostics.synchronous import decompose, synchronous_average
from diagnostics.tachless import TachlessTracker
from diagnostics.windows import INDEX_LIMIT, Gap, Windower, discontinuity

__all__ = [
    "ConditionMonitor", "ConditionMonitorState", "MonitorConfig", "Event", "FeatureEvent", "ChartEvent", "AlarmEvent",
    "GapEvent", "SensorFaultEvent", "BaselineEvent", "RejectEvent", "GEAR_INDICATORS", "TOOTH_FEATURES",
    "TOOTH_RESIDUAL", "CRACK_SIGNATURE", "default_points_per_revolution", "tooth_feature_names",
]

STATE_VERSION = 1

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
    if (type(samples) is np.ndarray and type(first_index) is int and tach_indices is None and samples.ndim == 1
            and samples.dtype.kind == "f" and 0 <= first_index <= INDEX_LIMIT - samples.size
            and np.isfinite(samples).all()):
        return None  # the usual chunk (a decoded payload): the checks below, in fewer steps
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


class ConditionMonitorState(BaseModel):
    """The whole ConditionMonitor (``ConditionMonitor.state()``, the ``monitor`` of a saved
    MonitorState): its configuration, baseline, windower, counters, phase I (PhaseOneState's
    fields), revolutions (RevolutionsState's), NA4's running variance (sum, count), the window
    indices skipped by gaps, the charts (AlarmTransitionsState's), the features left uncharted, where
    the revolutions come from, and the derived tach. A state of an older version lacks the last
    three and the newer counters: they default."""

    model_config = ConfigDict(extra="forbid")

    version: Literal[1]
    config: MonitorConfig
    baseline: Baseline | None
    windower: dict[str, Any]
    counters: dict[str, int]
    learning: dict[str, list[float]]
    learn_count: int
    learn_tsas: list[list[float]]
    reference: list[float] | None
    na4_denominators: list[float] = []  # absent before NA4 was learned against the whole phase I
    revolutions: list[list[float]]
    previous: tuple[int, list[float], list[int]] | None
    last_revolution: float | None
    residual_variance: tuple[float, int]
    skipped_windows: int = 0
    charts: list[tuple[str, str, dict[str, Any]]]
    out: list[tuple[str, str, bool]]
    missing: dict[str, str]
    tach_source: str | None = None
    tracker: dict[str, Any] | None = None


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
        cfg = self.config
        self._windower = Windower(cfg.window)
        # Accepted chunks (start, float64 samples, tach or None) that cannot complete a window yet:
        # they are windowed together once they can (see push), one pass per window instead of one
        # per chunk, with no delay (nothing comes out of the windows before one completes).
        self._queued: list[tuple[int, np.ndarray, np.ndarray | None]] = []
        self._queued_samples = 0
        self._names = cfg.feature_names
        self._synchronous = cfg.synchronous
        self.counters: dict[str, int] = dict.fromkeys(_COUNTERS, 0)
        # Where the revolutions come from: config.tach, "auto" until the first chunk decides it.
        self.tach_source: str = cfg.tach if self._synchronous else "none"
        self._tracker: TachlessTracker | None = None
        reference = None if reference_tsa is None else np.asarray(reference_tsa, dtype=np.float64).copy()
        if reference is not None and reference.shape != (cfg.points_per_revolution,):
            raise ParameterError(f"reference_tsa must have points_per_revolution = {cfg.points_per_revolution} points")
        self._phase_one = PhaseOne(self._names, cfg.points_per_revolution, reference)
        self._tooth = [n for n in cfg.features if n in TOOTH_FEATURES]
        self._signature = None if cfg.signature is None else np.asarray(cfg.signature, dtype=np.float64)
        self._revolutions = RevolutionTracker(cfg.points_per_revolution, cfg.tsa_revolutions)
        self._na4 = ResidualVariance()
        # Window indices that missing data skipped: after a forward gap the index goes on as if the
        # missing samples had made windows, so an index never repeats, even for a monitor restored
        # from a state saved before windows it had already numbered (see _cut).
        self._skipped = 0
        self._alarms = AlarmTransitions(self._names, cfg.chart_labels, cfg.charts)
        self.missing: dict[str, str] = {}
        self.baseline: Baseline | None = None
        if baseline is not None:
            baseline.check_geometry(cfg.geometry)
            self.baseline = baseline
            self.missing = self._alarms.design(baseline)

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
        reference = self._phase_one.reference
        return None if reference is None else reference.copy()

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
        return ConditionMonitor(self.config, self.baseline, self._phase_one.reference if self.baseline is not None else None)

    def alarms_active(self) -> dict[tuple[str, str], bool]:
        """(feature, chart) -> whether that chart is out of control now."""
        return self._alarms.active()

    def assume_alarms(self, raised: dict[tuple[str, str], bool]) -> None:
        """(feature, chart) -> out of control, as the stream's previous monitor published it: see
        AlarmTransitions.assume."""
        self._alarms.assume(raised)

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
            queued = self._queued
            expected = queued[-1][0] + len(queued[-1][1]) if queued else self.next_index
            kind = "none" if expected is None or first == expected else discontinuity(expected, first)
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
        # Converted to float64 once, when windowed (the windower and the derived tach do it).
        x = samples if type(samples) is np.ndarray else np.asarray(samples, dtype=np.float64)
        held = 0 if self._tracker is None else self._tracker.held
        if self._queued_samples + held + self._windower.pending + n < self.config.window:
            # Kept until it can complete a window: a copy of memory the caller may write again.
            self._queued.append((first, x.copy() if x.flags.writeable else x, tach))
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
        start, end = window.start_sample, window.end_sample
        faults = sensor_faults(window.samples, self.config.sensor)
        if faults:
            # Not a measurement of the machine: no features, nothing learned or charted, and no
            # revolution of it joins the synchronous average.
            self.counters["sensor_fault_windows"] += 1
            self._revolutions.forget()
            nan = dict.fromkeys(self._names, float("nan"))
            return [SensorFaultEvent(window.index, start, end, faults),
                    FeatureEvent(window.index, start, end, nan, self.phase)]
        values = self._features(window)
        events: list[Event] = [FeatureEvent(window.index, start, end, values, self.phase)]
        if self.baseline is None:
            self._phase_one.learn(values)
            if self._phase_one.count >= self.config.learn_windows:
                events.append(self._design(window.index))
            return events
        charted = self._alarms.update(window.index, start, end, values)
        for event in charted:
            if type(event) is AlarmEvent and event.transition == "raised":
                self.counters["alarms"] += 1
        events += charted
        return events

    def _design(self, window_index: int) -> BaselineEvent:
        """Phase I is complete: the baseline, and the charts designed from it."""
        baseline, missing = self._phase_one.design(
            self.config.sigma_estimator, self.config.geometry, self._tooth_values if self._tooth else None,
            self._na4.mean)
        if baseline is None:  # nothing could be designed: learn again from the next windows
            return BaselineEvent(window_index, None, missing)
        self.baseline = baseline
        self._alarms.design(baseline)
        self.missing = missing
        return BaselineEvent(window_index, baseline, missing)

    # -- features -------------------------------------------------------------------------------

    def _features(self, window) -> dict[str, float]:
        values: dict[str, float] = {}
        x = window.samples
        for name in self.config.features:
            if name in FEATURES:
                values[name] = FEATURES[name](x)
        if self._synchronous:
            values.update(self._synchronous_features(window))
        return {n: values[n] for n in self._names}

    def _synchronous_features(self, window) -> dict[str, float]:
        cfg = self.config
        nan = float("nan")
        revolutions = self._revolutions.revolutions(window)
        wanted = [n for n in cfg.features if n in GEAR_INDICATORS]
        values = {n: nan for n in wanted}
        for family in self._tooth:
            values.update(dict.fromkeys(tooth_feature_names(family, cfg.teeth), nan))
        if len(revolutions) == 0:
            return values
        tsa = synchronous_average(revolutions)
        signals = decompose(tsa, cfg.teeth, cfg.shaft_orders, cfg.sidebands)
        if "na4" in wanted:
            self._na4.add(residual_variance(signals))
        for name in wanted:
            if name == "na4":
                values[name] = na4(signals, self._na4.mean) if self._na4.count else nan
                if self.baseline is None and math.isfinite(values[name]):
                    self._phase_one.learn_na4_denominator(self._na4.mean)
            else:
                values[name] = GEAR_INDICATORS[name](signals)
        if self._tooth:
            reference = self._phase_one.reference
            if self.baseline is None:
                self._phase_one.learn_tsa(tsa)
            elif reference is not None:
                values.update(self._tooth_values(tsa, reference))
        return values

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

    # -- state ----------------------------------------------------------------------------------

    def snapshot(self) -> ConditionMonitorState:
        """The whole monitor as one typed model; :meth:`from_state` continues from it exactly."""
        # Queued chunks join the partial window: they cannot complete one (see push), so no event
        # comes out, and the saved state is the same whatever the chunking.
        self._release()
        return ConditionMonitorState.model_construct(
            version=STATE_VERSION,
            config=self.config,
            baseline=self.baseline,
            windower=self._windower.state(),
            counters=dict(self.counters),
            **dict(self._phase_one.state()),
            **dict(self._revolutions.state()),
            residual_variance=self._na4.state(),
            skipped_windows=self._skipped,
            **dict(self._alarms.state()),
            missing=dict(self.missing),
            tach_source=self.tach_source,
            tracker=None if self._tracker is None else self._tracker.state(),
        )

    def state(self) -> dict:
        """The whole monitor as JSON-ready data (:meth:`snapshot` dumped)."""
        return self.snapshot().model_dump(mode="json")

    @classmethod
    def from_state(cls, state: dict | ConditionMonitorState) -> ConditionMonitor:
        """Restore a monitor saved with :meth:`state` (or :meth:`snapshot`)."""
        if isinstance(state, dict):
            if state.get("version") != STATE_VERSION:
                raise StateError(f"monitor state version {state.get('version')!r}, expected {STATE_VERSION}")
            try:
                state = ConditionMonitorState.model_validate(state)
            except ValidationError as exc:
                e = exc.errors()[0]
                raise StateError(f"not a ConditionMonitor state ({'.'.join(map(str, e['loc']))}: {e['msg']})") from None
        monitor = cls(state.config)
        monitor.baseline = state.baseline
        monitor._windower = Windower.from_state(state.windower)
        monitor.counters = {**dict.fromkeys(_COUNTERS, 0), **state.counters}
        monitor._phase_one.restore(PhaseOneState.model_construct(
            learning=state.learning, learn_count=state.learn_count, learn_tsas=state.learn_tsas, reference=state.reference,
            na4_denominators=state.na4_denominators))
        monitor._revolutions.restore(RevolutionsState.model_construct(
            revolutions=state.revolutions, previous=state.previous, last_revolution=state.last_revolution))
        monitor._na4 = ResidualVariance(float(state.residual_variance[0]), int(state.residual_variance[1]))
        monitor._skipped = state.skipped_windows
        monitor._alarms.restore(AlarmTransitionsState.model_construct(charts=state.charts, out=state.out))
        monitor.missing = dict(state.missing)
        if state.tach_source is not None:  # absent before the derived tach
            monitor.tach_source = state.tach_source
        if state.tracker is not None:
            monitor._tracker = TachlessTracker.from_state(state.tracker)
        return monitor


def _length(samples: Any) -> int:
    """Number of samples in a chunk, as far as it can be told (for the rejection counters)."""
    if isinstance(samples, np.ndarray):
        return int(samples.size)
    try:
        return len(samples)
    except TypeError:
        return 0
