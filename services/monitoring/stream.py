"""One gearbox's stream as the monitor sees it: payloads in, the messages to publish out.

:class:`GearboxStream` wraps the gearbox's :class:`diagnostics.monitor.ConditionMonitor` with what
belongs to the wire: decoding the binary accel chunk and the Tach JSON, refusing a payload too
large to decode or a stream whose sample rate does not fit the monitor's geometry, the tach pulses
waiting for their samples, the sensor-fault status (raised by any refusal, discontinuity or faulty
window; cleared once a full window of good data has passed), the source that says it stopped, and
the sensor that falls silent. The checks of the samples themselves (non-finite, index range,
duplicate or late chunks, gaps, restarts, jumps) and their counters are the ConditionMonitor's: the
stream only turns its events into faults and messages.

No I/O and no clock: ``accept_*`` take payloads (and the caller's monotonic ``now``), ``flush``
returns the messages as (topic, chart, message) tuples. The monitor node (services/nodes/monitor.py)
and `gearmon analyze` (services/tools/analyze.py) both feed it, so that live and offline give the
same windows, features, charts and alarms, to the bit.
"""

from __future__ import annotations

import time
from functools import partial

import numpy as np
from pydantic import ValidationError

from diagnostics.errors import DiagnosticsError
from diagnostics.monitor import (
    AlarmEvent, BaselineEvent, ChartEvent, ConditionMonitor, FeatureEvent, GapEvent, RejectEvent, SensorFaultEvent,
)
from diagnostics.windows import INDEX_LIMIT
from schemas import accel_chunk
from schemas.messages import SOURCE_ROLES, Alarm, ChartPoint, FeatureSample, MonitorState, NodeStatus, Tach

# Largest chunk accepted, in samples (about 32 s at 30.8 kHz): bounds what one message can allocate.
MAX_CHUNK_SAMPLES = 1_000_000
# Pending tach pulses kept per gearbox while waiting for their samples, checked before a message's
# pulses are added; a tach message larger than MAX_TACH_BYTES is refused before it is parsed (at
# ~20 bytes a pulse, 50 000 pulses: a 1 000 000-sample block with a shaft at 1 kHz).
MAX_PENDING_PULSES = 10_000
MAX_TACH_BYTES = 1_000_000
FAULT_REASONS_KEPT = 5
_NO_PULSES = np.zeros(0, dtype=np.int64)
# Reasons a payload is refused, each counted as rejected_<reason> in the status (the
# ConditionMonitor's own reasons, e.g. "shape", are added as they occur).
REJECT_KINDS = ("undecodable", "oversize", "non_finite", "sample_rate", "stale", "tach", "index")
# The status counters, in the order they are published: the stream's own (payloads refused before
# the ConditionMonitor sees them, tach messages, silences) summed with the ConditionMonitor's.
STATUS_COUNTERS = (
    "chunks", "samples", "windows", "alarms", "rejected", "gaps", "missed_samples", "stale", "restarts", "jumps",
    "tach", "silences", "sensor_fault_windows", "far_pulses", *(f"rejected_{kind}" for kind in REJECT_KINDS),
)
# The ConditionMonitor's counters that a status does not publish.
_UNPUBLISHED = frozenset({"dropped_samples", "rejected_samples", "late_pulses"})
# Faults of the discontinuities the ConditionMonitor reports.
_BREAKS = {
    "restart": lambda e: "stream restarted at sample 0",
    "gap": lambda e: f"gap of {e.got_index - e.expected_index} samples before index {e.got_index}",
    "jump": lambda e: f"sample index jumped from {e.expected_index} to {e.got_index}: a new stream from there",
}


class GearboxStream:
    """One gearbox as the monitor sees it: its ConditionMonitor, wire checks, faults, counters.

    ``config_for_rate``: sample rate -> the MonitorConfig for a stream of that rate (the geometry
    settings resolved at the stream's own rate); None: the monitor's configured rate is the only
    one accepted.
    """

    def __init__(self, gearbox: str, monitor: ConditionMonitor, node: str, config_for_rate=None):
        self.gearbox = gearbox
        self.monitor = monitor
        self.config_for_rate = config_for_rate
        self.geometry_refused: str | None = None  # why the last stream's rate did not fit the geometry
        self.node = node
        self.sample_rate: float | None = None
        # What the stream counts itself: payloads refused before the monitor (by reason), tach
        # messages taken, silences, pulses too far ahead; the rest is the monitor's.
        self._counts = {"rejected": 0, "tach": 0, "silences": 0, "far_pulses": 0}
        self.faults: list[str] = []
        self.sensor_fault = False
        self._fault_until: int | None = None  # fault clears at the first window starting here or later
        self._pulses: list[int] = []
        self._out: list[tuple[str, str | None, object]] = []
        self.fault_changed = False
        self._last_window = (0, 0)
        self.heard_at: float | None = None  # the caller's clock when accel last arrived
        self.seen_at: float | None = None  # the caller's clock when the stream was made or last heard
        self.source_stopped = False  # the source said it stopped and sent nothing since
        self.silent = False  # no accel for the stale-after period: the sensor fault "stale"
        # A monitor group's member: its id and its ownership term of the gearbox, in every alarm.
        self.member: str | None = None
        self.term: int | None = None

    @classmethod
    def restored(cls, saved: MonitorState, node: str, config_for_rate=None) -> GearboxStream:
        """The stream of a saved :class:`~schemas.messages.MonitorState` (a state file, a query's
        answer), continuing exactly; raises DiagnosticsError or ValueError for one that is no state."""
        monitor = ConditionMonitor.from_state(saved.monitor)
        stream = cls(saved.gearbox, monitor, node, config_for_rate=config_for_rate)
        stream.source_stopped = saved.source_stopped
        stream.term = saved.term
        core = monitor.counters
        total = {k: int(v) for k, v in saved.counters.items()}
        if "stale" not in saved.monitor.get("counters", {}):
            # Saved before the ConditionMonitor counted the stream's discontinuities itself: its
            # "gaps" then counted every break; the status's counts are the ones to go on from.
            for key in ("gaps", "missed_samples", "stale", "restarts", "jumps"):
                core[key] = total.get(key, 0)
        # The stream's own share of each count: the status's less the monitor's.
        for key, value in total.items():
            own = value - core.get(key, 0)
            if own > 0 or key in stream._counts:
                stream._counts[key] = max(own, 0)
        return stream

    @property
    def counters(self) -> dict[str, int]:
        """The gearbox's counters as its status publishes them: the stream's and the monitor's."""
        core = self.monitor.counters
        own = self._counts
        counters = {}
        for key in STATUS_COUNTERS:
            counters[key] = own.get(key, 0) + core.get(key, 0)
        for source in (own, core):
            for key, value in source.items():
                if key not in counters and key not in _UNPUBLISHED:
                    counters[key] = own.get(key, 0) + core.get(key, 0)
        return counters

    # -- input ----------------------------------------------------------------------------------

    def _fault(self, reason: str) -> None:
        self.faults = (self.faults + [reason])[-FAULT_REASONS_KEPT:]
        if not self.sensor_fault:
            self.fault_changed = True
        self.sensor_fault = True
        self._fault_until = None

    def reject(self, kind: str, reason: str) -> None:
        """Refuse a payload before the monitor sees it: counted under ``rejected`` and
        ``rejected_<kind>``, a sensor fault."""
        self._counts["rejected"] += 1
        key = f"rejected_{kind.replace('-', '_')}"
        self._counts[key] = self._counts.get(key, 0) + 1
        self._fault(reason)

    def failed(self, exc: Exception) -> None:
        """An unexpected error while handling this gearbox's data: counted, a sensor fault."""
        self._counts["errors"] = self._counts.get("errors", 0) + 1
        self.reject("internal", f"internal error: {type(exc).__name__}: {exc}")

    def heard(self, now: float) -> None:
        """Accel arrived at ``now`` (the caller's monotonic clock): the sensor is alive."""
        self.heard_at = self.seen_at = now
        self.silent = False
        self.source_stopped = False

    def check_silence(self, now: float, stale_after: float) -> bool:
        """Whether the sensor has just gone silent: no accel for ``stale_after`` seconds since the last.

        A silent stream is a sensor fault "stale" until data resumes and a full window of it passes
        (as any other fault of the data). True only at the moment it starts, for the status to go out.
        """
        if self.silent or self.heard_at is None or now - self.heard_at < stale_after:
            return False
        self.silent = True
        self._counts["silences"] += 1
        self._fault(f"stale: no accel for {now - self.heard_at:.1f} s")
        return True

    def accept_status(self, payload: bytes) -> bool:
        """A status on the gearbox's key: a source (simulator, ingest, sensor) that says it stopped
        ended its stream on purpose, so its silence is not a dead sensor. Anything else, or an
        unreadable status, is not this node's business and is ignored. True when the stream has just been ended so."""
        try:
            status = NodeStatus.model_validate_json(payload)
        except ValidationError:
            return False
        if status.role in SOURCE_ROLES and status.state == "stopped" and not self.source_stopped:
            self.heard_at = None
            self.source_stopped = True
            return True
        return False

    def accept_tach(self, payload: bytes) -> None:
        if len(payload) > MAX_TACH_BYTES:
            self.reject("tach", f"oversize tach message of {len(payload)} bytes (at most {MAX_TACH_BYTES})")
            return
        try:
            tach = Tach.model_validate_json(payload)
        except ValidationError as exc:
            self.reject("tach", f"bad tach payload: {exc.errors()[0]['msg']}")
            return
        problem = _tach_problem(tach, len(self._pulses))
        if problem is not None:
            self.reject("tach", problem)
            return
        self._counts["tach"] += 1
        self._pulses.extend(tach.pulse_indices)

    def accept_accel(self, payload: bytes) -> None:
        """An accel chunk: decoded, its rate checked, pushed into the monitor; the messages its
        events make wait for :meth:`flush` (:meth:`due` says when there are some)."""
        if len(payload) > accel_chunk.HEADER_SIZE + 4 * MAX_CHUNK_SAMPLES:
            self.reject("oversize", f"oversize chunk of {len(payload)} bytes (at most {MAX_CHUNK_SAMPLES} samples)")
            return
        try:
            chunk = accel_chunk.decode(payload)
        except accel_chunk.ChunkDecodeError as exc:
            self.reject("undecodable", f"undecodable accel chunk: {exc}")
            return
        n = chunk.samples.size
        if n == 0:
            return
        if self.sample_rate is None or chunk.first_index == 0:
            if not self._geometry_accepts(chunk.sample_rate):
                return
            self.sample_rate = chunk.sample_rate
        elif chunk.sample_rate != self.sample_rate:
            self.reject("sample_rate", f"sample rate changed from {self.sample_rate:g} to {chunk.sample_rate:g} Hz")
            return
        first = chunk.first_index
        pulses = self._pulses_of(first, first + n) if self._pulses or self._counts["tach"] else None
        events = self.monitor.push(first, chunk.samples, pulses)
        if events or self.sensor_fault:
            self._handle(events, first)

    def _pulses_of(self, start: int, end: int) -> np.ndarray | None:
        """The waiting tach pulses of the samples [start, end), taken out of the wait; None when the
        stream has no tach channel."""
        if not self._pulses:
            # The stream has a tach channel, with no pulse here.
            return _NO_PULSES if self._counts["tach"] else None
        # Pulses wait for the samples of the next blocks at most: any further ahead (a tach message
        # far in the future) would be scanned here at every chunk for ever.
        horizon = end + MAX_CHUNK_SAMPLES
        mine, later, far = [], [], 0
        for p in self._pulses:
            if p >= horizon:
                far += 1
            elif p >= end:
                later.append(p)
            elif p >= start:
                mine.append(p)
        self._counts["far_pulses"] += far
        self._pulses = later
        return np.asarray(mine, dtype=np.int64)

    def _geometry_accepts(self, rate: float) -> bool:
        """Whether the monitor's geometry takes a stream of ``rate`` Hz. A monitor that has seen no
        samples yet is configured for the stream's own rate (unless the settings fix the rate); a
        stream of another rate than the monitor's is refused (sensor fault), never windowed wrongly."""
        monitor = self.monitor
        if rate != monitor.config.sample_rate and self.config_for_rate is not None and not monitor.counters["samples"]:
            try:
                config = self.config_for_rate(rate)
                if config != monitor.config:
                    self.monitor = ConditionMonitor(config, baseline=monitor.baseline)
            except (ValueError, DiagnosticsError) as exc:
                self.geometry_refused = f"sample rate {rate:g} Hz: {str(exc).splitlines()[0]}"
                self.reject("sample_rate", self.geometry_refused)
                return False
        configured = self.monitor.config.sample_rate
        if rate != configured:
            self.geometry_refused = f"sample rate {rate:g} Hz, but the monitor is set for {configured:g} Hz"
            self.reject("sample_rate", self.geometry_refused)
            return False
        return True

    # -- output ---------------------------------------------------------------------------------

    def due(self) -> bool:
        """Whether messages wait for :meth:`flush`."""
        return bool(self._out)

    def flush(self, final: bool = False) -> list[tuple[str, str | None, object]]:
        """The messages the monitor's events made since the last flush, as (topic, chart, message).
        Alarms come as models; features and chart points as a call that builds the model, so that
        the node can put a turn's alarms before it spends time on the rest; "baseline" carries the
        BaselineEvent. ``final``: the stream has ended, what the monitor still holds (a derived
        tach's delay) too."""
        if final:
            self._handle(self.monitor.finish(), None)
        out, self._out = self._out, []
        return out

    def _handle(self, events, first: int | None) -> None:
        """The messages of the events of one push, into the outbox; ``first``: the index of the
        chunk pushed (None: no chunk, the end of the stream)."""
        if not events and first is None:
            return
        refused = False
        for event in events:
            if isinstance(event, GapEvent):
                self._fault(_BREAKS[event.kind](event))
            elif isinstance(event, RejectEvent):
                refused = True
                self._fault(event.detail)
        # The fault clears at the first window that starts at or after the first good chunk since.
        if first is not None and not refused and self.sensor_fault and self._fault_until is None:
            self._fault_until = first
        fs = self.sample_rate or 1.0
        out = self._out
        for event in events:
            if isinstance(event, FeatureEvent):
                # Chart points and alarms of a window follow its FeatureEvent.
                self._last_window = (event.start_sample, event.end_sample)
                if self._fault_until is not None and event.start_sample >= self._fault_until:
                    self.sensor_fault, self._fault_until, self.faults = False, None, []
                    self.fault_changed = True
                out.append(("feature", None, partial(self._feature_sample, event, fs)))
            elif isinstance(event, ChartEvent):
                out.append(("chart", event.chart, partial(self._chart_point, event, self._last_window, fs)))
            elif isinstance(event, AlarmEvent):
                out.append(("alarm", None, Alarm(
                    gearbox=self.gearbox, chart=event.chart, feature=event.feature,
                    window_index=event.window_index, window_start_s=event.start_sample / fs,
                    window_end_s=event.end_sample / fs, statistic=event.statistic, cl=event.cl,
                    ucl=event.ucl, lcl=event.lcl, direction=event.direction,
                    transition=event.transition, severity=event.severity, member=self.member, term=self.term,
                )))
            elif isinstance(event, SensorFaultEvent):
                # Comes before its window's FeatureEvent, which then does not clear the fault.
                self._fault(f"sensor fault in window {event.window_index}: {'; '.join(event.faults)}")
            elif isinstance(event, BaselineEvent):
                out.append(("baseline", None, event))

    def _feature_sample(self, event: FeatureEvent, fs: float) -> FeatureSample:
        return FeatureSample(
            gearbox=self.gearbox, window_index=event.window_index,
            window_start_index=event.start_sample, window_start_s=event.start_sample / fs,
            window_end_s=event.end_sample / fs, phase=event.phase,
            values={k: (v if np.isfinite(v) else None) for k, v in event.values.items()},
        )

    def _chart_point(self, event: ChartEvent, window: tuple[int, int], fs: float) -> ChartPoint:
        p = event.point
        return ChartPoint(
            gearbox=self.gearbox, chart=event.chart, feature=event.feature,
            window_index=event.window_index, window_start_s=window[0] / fs, window_end_s=window[1] / fs,
            x=p.x, statistic=p.statistic, cl=p.cl, ucl=p.ucl, lcl=p.lcl, out_of_control=p.out_of_control,
            direction=p.direction, extra=_json_safe(p.extra),
        )

    # -- reporting ------------------------------------------------------------------------------

    def count(self, key: str, n: int = 1) -> None:
        """Add to one of the stream's own counters (published in its status, kept in its state)."""
        self._counts[key] = self._counts.get(key, 0) + n

    def status(self, node_counters: dict[str, int] | None = None, node_faults: list[str] | None = None,
               group=None) -> NodeStatus:
        """The gearbox's status; ``node_counters`` and ``node_faults``: the node's own (the same in
        every gearbox's status: ids refused, state not saved, ...); ``group``: its GroupMembership."""
        self.fault_changed = False
        last = self.monitor.next_index
        return NodeStatus(
            gearbox=self.gearbox, node=self.node, role="monitor", state=self.monitor.phase,
            sensor_fault=self.sensor_fault, faults=list(self.faults),
            counters={**self.counters, **self._derived_tach_counters(), **(node_counters or {})},
            node_faults=list(node_faults or ()),
            last_index=None if last is None else last - 1, wall_time_s=time.time(), group=group,
        )

    def _derived_tach_counters(self) -> dict[str, int]:
        """The derived tach's counters, when the revolutions come from the signal."""
        tracker = self.monitor.tracker
        if tracker is None:
            return {}
        c = tracker.counters
        return {"derived_revolutions": c["pulses"], "derived_locks": c["locks"], "derived_lost_locks": c["losses"],
                "derived_failed_searches": c["failed_searches"]}

    def state(self) -> MonitorState:
        baseline = self.monitor.baseline
        return MonitorState(
            gearbox=self.gearbox, node=self.node, phase=self.monitor.phase,
            baseline=None if baseline is None else baseline.model_dump(mode="json"),
            monitor=self.monitor.state(), counters=self.counters, source_stopped=self.source_stopped,
            term=self.term,
        )


def _tach_problem(tach: Tach, pending: int) -> str | None:
    """Why a tach message cannot be used, or None: its pulses must lie in its own block, the block
    no longer than a chunk, and the pulses must fit beside the ``pending`` ones."""
    start, end, pulses = tach.block_start_index, tach.block_end_index, tach.pulse_indices
    if not start <= end <= INDEX_LIMIT:
        return f"bad tach block [{start}, {end})"
    if end - start > MAX_CHUNK_SAMPLES:
        return f"tach block of {end - start} samples (at most {MAX_CHUNK_SAMPLES})"
    if pulses and not (start <= min(pulses) and max(pulses) < end):
        return f"tach pulses outside their block [{start}, {end})"
    if pending + len(pulses) > MAX_PENDING_PULSES:
        return f"{len(pulses)} tach pulses with {pending} waiting: more than {MAX_PENDING_PULSES}"
    return None


def _json_safe(extra: dict) -> dict:
    """Chart extras with non-finite floats as null (JSON has no NaN)."""
    return {
        k: (None if isinstance(v, float) and not np.isfinite(v) else list(v) if isinstance(v, tuple) else v)
        for k, v in extra.items()
    }
