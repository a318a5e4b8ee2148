"""Window the acceleration stream, update the control charts, publish features, chart points, alarms.

Subscribes to gearmon/<PATTERN>/accel and /tach (one or many gearboxes; wildcards) and keeps one
diagnostics.monitor.ConditionMonitor per gearbox, fed by sample index: windows are the same whatever
the chunking or the arrival times. Phase I learns the baseline on the first --learn windows (or
--baseline FILE skips it), then phase II charts every window. Publishes per gearbox:

    gearmon/<gearbox>/feature        every window's features
    gearmon/<gearbox>/chart/<chart>  every chart point (phase II)
    gearmon/<gearbox>/alarm          transitions only: raised / cleared
    gearmon/<gearbox>/status         once a second, and at once when a sensor fault starts or ends

and answers the query gearmon/<gearbox>/state (baseline, chart states, counters). The learned
baseline and the chart state are saved under --state-dir and restored on restart.

Bad data never stops the node: an undecodable, oversize, non-finite, duplicated or out-of-order
chunk, or one whose sample rate changed, is rejected and counted; gaps are counted in samples;
either raises a sensor-fault status (a fault of the data, distinct from a machine alarm) that clears
once a full window of good data has passed. No rejected sample reaches a chart. A gearbox already
seen, or restored from --state-dir at start, that sends no accel for --stale-after wall seconds
(a dead sensor) gets the sensor fault "stale", published at once and cleared the same way when its
data resumes; a simulator that publishes its "stopped" status ended its stream on purpose and is
not reported. A window that is a flat line, clipped or spiky (diagnostics.sensor) is a sensor fault
too and is never charted. A jump of the sample index too large for a gap is a new stream, taken with
the same baseline and charts. At most --max-gearboxes gearboxes are watched (idle ones make room);
keys with an invalid gearbox id and refused gearboxes are counted in every status. A state dir that
cannot be written is reported in every status (node_faults) and the node goes on monitoring.
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import os
import sys
import threading
import time
from functools import partial
from pathlib import Path

import numpy as np
import zenoh
from pydantic import ValidationError

from diagnostics.windows import INDEX_LIMIT, discontinuity
from schemas import accel_chunk, keys
from schemas.messages import SOURCE_ROLES, Alarm, ChartPoint, FeatureSample, MonitorState, NodeStatus, Tach
from schemas.geometry import add_geometry_arguments, add_tach_arguments
from services.settings import STREAM_RATE_HELP, MonitorNodeConfig, add_config_argument, default_help, features_help, load
from services.nodes.session import add_session_arguments, node_id, open_session, stop_event_on_signals

# Largest chunk accepted, in samples (about 32 s at 30.8 kHz): bounds what one message can allocate.
MAX_CHUNK_SAMPLES = 1_000_000
# Pending tach pulses kept per gearbox while waiting for their samples, checked before a message's
# pulses are added; a tach message larger than MAX_TACH_BYTES is refused before it is parsed (at
# ~20 bytes a pulse, 50 000 pulses: a 1 000 000-sample block with a shaft at 1 kHz).
MAX_PENDING_PULSES = 10_000
MAX_TACH_BYTES = 1_000_000
FAULT_REASONS_KEPT = 5
# Samples buffered between zenoh and the loop.
INBOX = 4096
# The most samples taken from the inbox per loop turn before they are handled. Taking them in one
# run wakes zenoh's receive thread once per batch when the inbox is full, not once per sample; the
# features and chart points of a turn are built and put together at its end (alarms at once), so a
# turn bounds their delay: 256 chunks are about 5 ms of work at full load (docs/benchmarks.md, stream).
BATCH = 256
# A gearbox's saved chart state in --state-dir is <gearbox> + this (beside <gearbox>.baseline.json).
STATE_SUFFIX = ".state.json"
# Keys whose route is remembered: the keys of every watched gearbox fit many times over, and keys
# of no interest (other nodes' output) are remembered only up to this bound, so random keys cannot
# grow it without limit.
MAX_ROUTES = 100_000
# Reasons a payload is refused, each counted as rejected_<reason> (ConditionMonitor's own reasons,
# e.g. "shape", are added as they occur).
_NO_PULSES = np.zeros(0, dtype=np.int64)
REJECT_KINDS = ("undecodable", "oversize", "non_finite", "sample_rate", "stale", "tach", "index")


def configure(parser) -> None:
    parser.add_argument("--gearbox", default=None, metavar="PATTERN",
                        help=default_help(MonitorNodeConfig, "gearbox", "gearbox id or pattern (gb-*, *)"))
    phase = parser.add_mutually_exclusive_group()
    phase.add_argument("--learn", type=int, default=None, metavar="N",
                       help=default_help(MonitorNodeConfig, "learn", "phase I: learn the baseline on the first N windows"))
    phase.add_argument("--baseline", type=Path, default=None, metavar="FILE",
                       help="a saved baseline (JSON, schemas/json/baseline.schema.json): skip phase I")
    parser.add_argument("--features", nargs="+", default=None, metavar="NAME",
                        help=features_help())
    parser.add_argument("--charts", nargs="+", default=None, metavar="NAME",
                        help=default_help(MonitorNodeConfig, "charts", "control charts (shewhart, ewma, cusum)"))
    parser.add_argument("--detector", type=Path, default=None, metavar="FILE.json",
                        help="a detector preset (gearmon study / gearmon signature write them; "
                        "schemas/json/detector.schema.json): its features, charts, learn windows and signature; "
                        "--features/--charts/--learn and the geometry flags override it")
    add_geometry_arguments(parser, sample_rate=True, sample_rate_help=STREAM_RATE_HELP)
    add_tach_arguments(parser)
    parser.add_argument("--state-dir", type=Path, default=None, metavar="DIR",
                        help=default_help(MonitorNodeConfig, "state_dir", "where baselines and chart states are saved"))
    parser.add_argument("--stale-after", type=float, default=None, metavar="S",
                        help=default_help(MonitorNodeConfig, "stale_after",
                                          "wall seconds without accel from a gearbox already seen before its "
                                          "sensor fault 'stale' (a dead sensor); cleared when data resumes"))
    parser.add_argument("--max-gearboxes", type=int, default=None, metavar="N",
                        help=default_help(MonitorNodeConfig, "max_gearboxes",
                                          "gearboxes watched at once; the data of more is refused and counted "
                                          "(gearboxes_refused in every status)"))
    parser.add_argument("--evict-after", type=float, default=None, metavar="S",
                        help=default_help(MonitorNodeConfig, "evict_after",
                                          "wall seconds without accel after which a gearbox is dropped: at once if "
                                          "it never made a window, else when a new gearbox needs its place"))
    add_session_arguments(parser)
    add_config_argument(parser)


def _atomic_write(path: Path, text: str) -> None:
    """Write ``path`` whole or not at all: through a temporary file, removed if the write fails."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def check_state_dir(path: Path | None) -> None:
    """A state directory the monitor can write, created if missing; else UsageError, before any
    connection is made."""
    from services.errors import UsageError, make_directory

    if path is None:
        return
    make_directory(path, "--state-dir")
    probe = path / f".probe-{os.getpid()}{STATE_SUFFIX}.tmp"
    try:
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"--state-dir {path} is not writable: {exc.strerror or exc}") from None


class GearboxStream:
    """One gearbox as the monitor sees it: its ConditionMonitor, continuity checks, faults, counters.

    Pure with respect to I/O: ``accept`` takes payloads, ``flush`` returns the messages to publish
    as (topic, chart, model) tuples, so the node loop stays a thin shell around it.
    """

    def __init__(self, gearbox: str, monitor, node: str, config_for_rate=None):
        self.gearbox = gearbox
        self.monitor = monitor
        # sample rate -> the MonitorConfig for a stream of that rate (the geometry settings resolved
        # at the stream's own rate); None: the monitor's configured rate is the only one accepted.
        self.config_for_rate = config_for_rate
        self.geometry_refused: str | None = None  # why the last stream's rate did not fit the geometry
        self.node = node
        self.sample_rate: float | None = None
        self.counters = {
            "chunks": 0, "samples": 0, "windows": 0, "alarms": 0, "rejected": 0, "gaps": 0,
            "missed_samples": 0, "stale": 0, "restarts": 0, "jumps": 0, "tach": 0, "silences": 0,
            "sensor_fault_windows": 0, "far_pulses": 0,
            # rejections by reason (they add up to "rejected")
            **{f"rejected_{kind}": 0 for kind in REJECT_KINDS},
        }
        self.faults: list[str] = []
        self.sensor_fault = False
        self._fault_until: int | None = None  # fault clears at the first window starting here or later
        self._pending: list[tuple[int, np.ndarray]] = []
        self._pending_samples = 0
        # Samples already in the ConditionMonitor's partial window (None: not known, e.g. after a
        # restore, until the next window resynchronises it). Pushing only when the pending samples
        # complete a window makes one push per window instead of one per chunk, with no added delay:
        # nothing can come out of the monitor before a window completes.
        self._fill: int | None = 0 if monitor.next_index is None else None
        self._discontinuity = False
        self._pulses: list[int] = []
        self._next: int | None = monitor.next_index
        self.fault_changed = False
        self._last_window = (0, 0)
        self.heard_at: float | None = None  # the node's clock when accel last arrived
        self.seen_at: float | None = None  # the node's clock when the stream was made or last heard
        self.source_stopped = False  # the source said it stopped and sent nothing since
        self.silent = False  # no accel for the stale-after period: the sensor fault "stale"
        self._zeros = np.zeros(0, dtype=np.float32)
        # Its input keys, declared to zenoh: an incoming sample whose key is declared skips matching
        # against the session's hundreds of publishers (measured: the receive thread's cost per
        # chunk falls from ~24 to ~9 us with 1 200 publishers).
        self.declared: list = []

    # -- input ----------------------------------------------------------------------------------

    def _fault(self, reason: str) -> None:
        self.faults = (self.faults + [reason])[-FAULT_REASONS_KEPT:]
        if not self.sensor_fault:
            self.fault_changed = True
        self.sensor_fault = True
        self._fault_until = None

    def reject(self, kind: str, reason: str) -> None:
        """Refuse a payload: counted under ``rejected`` and ``rejected_<kind>``, a sensor fault."""
        self.counters["rejected"] += 1
        key = f"rejected_{kind.replace('-', '_')}"
        self.counters[key] = self.counters.get(key, 0) + 1
        self._fault(reason)

    def heard(self, now: float) -> None:
        """Accel arrived at ``now`` (the node's monotonic clock): the sensor is alive."""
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
        self.counters["silences"] += 1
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
        self.counters["tach"] += 1
        self._pulses.extend(tach.pulse_indices)

    def accept_accel(self, payload: bytes) -> None:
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
        # NaN or Inf anywhere makes the dot product with zeros NaN (a finite x times 0 is 0, never
        # an overflow): one BLAS call, about 3x cheaper per chunk than a float64 sum.
        if len(self._zeros) != n:
            self._zeros = np.zeros(n, dtype=chunk.samples.dtype)
        if not math.isfinite(chunk.samples.dot(self._zeros)):
            self.reject("non_finite", f"non-finite samples in the chunk at index {chunk.first_index}")
            return
        first = chunk.first_index
        if first + n > INDEX_LIMIT:
            self.reject("index", f"the chunk at index {first} ends past the largest sample index {INDEX_LIMIT}")
            return
        expected = self._next
        kind = "none" if expected is None else discontinuity(expected, first)
        if kind == "late":
            # A duplicate or a late, reordered chunk: its samples are already past.
            self.counters["stale"] += 1
            self.reject("stale", f"stale chunk at index {first}, expected {expected}")
            return
        if kind != "none":
            self._discontinuity = True
        if kind == "restart":
            self.counters["restarts"] += 1
            self._fault("stream restarted at sample 0")
        elif kind == "gap":
            self.counters["gaps"] += 1
            self.counters["missed_samples"] += first - expected
            self._fault(f"gap of {first - expected} samples before index {first}")
        elif kind == "jump":
            # Too far to be the same stream (diagnostics.windows.MAX_GAP_SAMPLES): a new one starts
            # here, with the same baseline and charts; nothing is counted as missed.
            self.counters["jumps"] += 1
            self._fault(f"sample index jumped from {expected} to {first}: a new stream from there")
        self.counters["chunks"] += 1
        self.counters["samples"] += n
        self._pending.append((chunk.first_index, chunk.samples))
        self._pending_samples += n
        self._next = chunk.first_index + n
        if self.sensor_fault and self._fault_until is None:
            self._fault_until = chunk.first_index

    def _geometry_accepts(self, rate: float) -> bool:
        """Whether the monitor's geometry takes a stream of ``rate`` Hz. A monitor that has seen no
        samples yet is configured for the stream's own rate (unless the settings fix the rate); a
        stream of another rate than the monitor's is refused (sensor fault), never windowed wrongly."""
        from diagnostics.errors import DiagnosticsError
        from diagnostics.monitor import ConditionMonitor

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

    # -- processing -----------------------------------------------------------------------------

    def _runs(self):
        """Pending chunks merged into contiguous runs: fewer, larger pushes, the same windows."""
        runs, start, parts, end = [], None, [], None
        for first, samples in self._pending:
            if parts and first == end:
                parts.append(samples)
                end += len(samples)
                continue
            if parts:
                runs.append((start, parts))
            start, parts, end = first, [samples], first + len(samples)
        if parts:
            runs.append((start, parts))
        self._pending = []
        self._pending_samples = 0
        self._discontinuity = False
        for start, parts in runs:
            yield start, parts[0] if len(parts) == 1 else np.concatenate(parts)

    @property
    def pending(self) -> int:
        """Samples received and not yet pushed into the ConditionMonitor."""
        return self._pending_samples

    def due(self) -> bool:
        """Whether the pending samples complete a window (or follow a gap): time to push them."""
        if not self._pending:
            return False
        if self._fill is None or self._discontinuity:
            return True
        return self._pending_samples >= self.monitor.config.window - self._fill

    def flush(self, final: bool = False) -> list[tuple[str, str | None, object]]:
        """Push what arrived into the ConditionMonitor; the messages its events make, as (topic,
        chart, message). Alarms come as models; features and chart points as a call that builds
        the model, so that the node can put a turn's alarms before it spends time on the rest.
        ``final``: the stream has ended, what the monitor still holds (a derived tach's delay) too."""
        out = []
        fs = self.sample_rate or 1.0
        for start, samples in self._runs():
            end = start + len(samples)
            pulses = None
            if self._pulses:
                # Pulses wait for the samples of the next blocks at most: any further ahead (a tach
                # message far in the future) would be scanned here at every push for ever.
                horizon = end + MAX_CHUNK_SAMPLES
                mine, later, far = [], [], 0
                for p in self._pulses:
                    if p >= horizon:
                        far += 1
                    elif p >= end:
                        later.append(p)
                    elif p >= start:
                        mine.append(p)
                self.counters["far_pulses"] += far
                self._pulses = later
                pulses = np.asarray(mine, dtype=np.int64)
            elif self.counters["tach"]:  # the stream has a tach channel, with no pulse here
                pulses = _NO_PULSES
            self._handle(self.monitor.push(start, samples, pulses), start, end, out, fs)
        if final:
            end = self._next if self._next is not None else 0
            self._handle(self.monitor.finish(), end, end, out, fs)
        return out

    def _handle(self, events, start: int, end: int, out: list, fs: float) -> None:
        """The messages of the events of one contiguous run of samples [start, end), into ``out``."""
        from diagnostics.monitor import (
            AlarmEvent, BaselineEvent, ChartEvent, FeatureEvent, GapEvent, RejectEvent, SensorFaultEvent,
        )

        window_end = gap = rejected = None
        for event in events:
            if isinstance(event, FeatureEvent):
                window_end = event.end_sample
                # Chart points and alarms of a window follow its FeatureEvent.
                self._last_window = (event.start_sample, event.end_sample)
                self.counters["windows"] += 1
                if self._fault_until is not None and event.start_sample >= self._fault_until:
                    self.sensor_fault, self._fault_until, self.faults = False, None, []
                    self.fault_changed = True
                out.append(("feature", None, partial(self._feature_sample, event, fs)))
            elif isinstance(event, ChartEvent):
                out.append(("chart", event.chart, partial(self._chart_point, event, self._last_window, fs)))
            elif isinstance(event, AlarmEvent):
                if event.transition == "raised":
                    self.counters["alarms"] += 1
                out.append(("alarm", None, Alarm(
                    gearbox=self.gearbox, chart=event.chart, feature=event.feature,
                    window_index=event.window_index, window_start_s=event.start_sample / fs,
                    window_end_s=event.end_sample / fs, statistic=event.statistic, cl=event.cl,
                    ucl=event.ucl, lcl=event.lcl, direction=event.direction,
                    transition=event.transition, severity=event.severity,
                )))
            elif isinstance(event, SensorFaultEvent):
                # Comes before its window's FeatureEvent, which then does not clear the fault.
                self.counters["sensor_fault_windows"] += 1
                self._fault(f"sensor fault in window {event.window_index}: {'; '.join(event.faults)}")
            elif isinstance(event, BaselineEvent):
                out.append(("baseline", None, event))
            elif isinstance(event, RejectEvent):
                rejected = True
                self.reject(event.reason, f"{event.reason}: {event.detail}")
            elif isinstance(event, GapEvent):
                gap = True
        # Where the monitor's partial window now stands (a run is contiguous: a gap is at its start).
        if rejected:
            self._fill = None
        elif window_end is not None:
            self._fill = end - window_end
        elif gap:
            self._fill = end - start
        elif self._fill is not None:
            self._fill += end - start

    def _feature_sample(self, event, fs: float) -> FeatureSample:
        return FeatureSample(
            gearbox=self.gearbox, window_index=event.window_index,
            window_start_index=event.start_sample, window_start_s=event.start_sample / fs,
            window_end_s=event.end_sample / fs, phase=event.phase,
            values={k: (v if np.isfinite(v) else None) for k, v in event.values.items()},
        )

    def _chart_point(self, event, window: tuple[int, int], fs: float) -> ChartPoint:
        p = event.point
        return ChartPoint(
            gearbox=self.gearbox, chart=event.chart, feature=event.feature,
            window_index=event.window_index, window_start_s=window[0] / fs, window_end_s=window[1] / fs,
            x=p.x, statistic=p.statistic, cl=p.cl, ucl=p.ucl, lcl=p.lcl, out_of_control=p.out_of_control,
            direction=p.direction, extra=_json_safe(p.extra),
        )

    # -- reporting ------------------------------------------------------------------------------

    def status(self, node_counters: dict[str, int] | None = None, node_faults: list[str] | None = None) -> NodeStatus:
        """The gearbox's status; ``node_counters`` and ``node_faults``: the node's own (the same in
        every gearbox's status: ids refused, state not saved, ...)."""
        self.fault_changed = False
        return NodeStatus(
            gearbox=self.gearbox, node=self.node, role="monitor", state=self.monitor.phase,
            sensor_fault=self.sensor_fault, faults=list(self.faults),
            counters={**self.counters, **self._derived_tach_counters(), **(node_counters or {})},
            node_faults=list(node_faults or ()),
            last_index=None if self._next is None else self._next - 1, wall_time_s=time.time(),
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
            monitor=self.monitor.state(), counters=dict(self.counters), source_stopped=self.source_stopped,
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


class MonitorNode:
    """The streams of every gearbox this node watches, their files and their publishers."""

    def __init__(self, config: MonitorNodeConfig, session, node: str):
        self.config = config
        self.session = session
        self.node = node
        self.streams: dict[str, GearboxStream] = {}
        self._publishers: dict[str, object] = {}
        # What each key is, decided once: (topic, stream), or None for a key of no interest.
        self._routes: dict[str, tuple[str, GearboxStream] | None] = {}
        # Features and chart points waiting for the end of the loop turn: (stream, publisher, build).
        self._outbox: list[tuple[GearboxStream, object, object]] = []
        # When the long-lived objects grew (a gearbox, a baseline): frozen a second later, see freeze().
        self._grown_at: float | None = None
        self.ignored_keys = 0
        # The node's own counters, in every gearbox's status: data on keys whose gearbox id is not
        # valid, data of new gearboxes refused because max_gearboxes are watched, gearboxes
        # dropped after evict_after without data, state or baseline files that could not be written.
        self.node_counters = {"invalid_ids": 0, "gearboxes_refused": 0, "gearboxes_evicted": 0, "save_errors": 0}
        self.save_error: str | None = None  # why the last save failed, until one succeeds
        self._refusals_said = 0.0  # the node's clock when refusals were last reported on stderr
        self._evictable_at = 0.0  # no stream can be evicted before this time (a lower bound)
        self._order: list[str] = []  # gearboxes in the order first seen, for housekeeping
        self._cursor = -1
        self._baseline = None
        if config.baseline is not None:
            self._baseline = config.load_baseline()
        if config.state_dir is not None:
            config.state_dir.mkdir(parents=True, exist_ok=True)

    def config_for_rate(self, sample_rate: float):
        """The MonitorConfig of a new gearbox whose stream has this sample rate."""
        return self.config.monitor_config(sample_rate=sample_rate)

    def _say(self, text: str) -> None:
        print(f"gearmon monitor {self.node}: {text}", file=sys.stderr, flush=True)

    def _paths(self, gearbox: str) -> tuple[Path, Path] | None:
        d = self.config.state_dir
        return None if d is None else (d / f"{gearbox}{STATE_SUFFIX}", d / f"{gearbox}.baseline.json")

    def stream(self, gearbox: str) -> GearboxStream | None:
        """The stream of ``gearbox``, created (or restored from the state dir) on first sight;
        None for a key whose gearbox id is not valid (counted in ``ignored_keys``)."""
        stream = self.streams.get(gearbox)
        if stream is not None:
            return stream
        try:
            keys.check_gearbox_id(gearbox)
        except ValueError as exc:
            self.ignored_keys += 1
            self.node_counters["invalid_ids"] += 1
            if self.ignored_keys == 1:
                self._say(f"ignoring data on keys with an invalid gearbox id: {exc}")
            return None
        if len(self.streams) >= self.config.max_gearboxes and not self._make_room(time.monotonic()):
            self.node_counters["gearboxes_refused"] += 1
            self._say_refusals(gearbox)
            return None
        from diagnostics.errors import DiagnosticsError
        from diagnostics.monitor import ConditionMonitor

        monitor = saved = None
        paths = self._paths(gearbox)
        if paths is not None and paths[0].exists():
            try:
                saved = MonitorState.model_validate_json(paths[0].read_text())
                monitor = ConditionMonitor.from_state(saved.monitor)
                self._say(f"{gearbox}: resumed from {paths[0]} ({monitor.phase}, "
                          f"{monitor.counters.get('windows', 0)} windows so far)")
            except (ValidationError, DiagnosticsError, ValueError) as exc:
                self._say(f"{gearbox}: ignoring unreadable saved state {paths[0]}: {exc}")
                saved = monitor = None
        if monitor is None:
            monitor = ConditionMonitor(self.config.monitor_config(), baseline=self._baseline)
            self._say(f"{gearbox}: {'monitoring with the given baseline' if self._baseline else 'learning the baseline'}")
        stream = GearboxStream(gearbox, monitor, self.node, config_for_rate=self.config_for_rate)
        if saved is not None:
            stream.source_stopped = saved.source_stopped
            stream.counters.update({k: int(v) for k, v in saved.counters.items() if k in stream.counters})
        self.streams[gearbox] = stream
        # Spread the gearboxes' status and save times over their periods.
        now, phase = time.monotonic(), (len(self._order) % 64) / 64
        stream.seen_at = now
        self._grown_at = now
        stream.next_status = now + phase * self.config.status_period
        stream.next_save = now + (1 + phase) * self.config.save_period
        self._order.append(gearbox)
        # Declare every publisher of the gearbox now, before its data flows.
        g = gearbox
        stream.declared = [self.session.declare_keyexpr(keys.accel(g)), self.session.declare_keyexpr(keys.tach(g))]
        for key in [keys.feature(g), *(keys.chart(g, c) for c in monitor.config.chart_labels)]:
            self.publisher(key)
        for key in (keys.alarm(g), keys.status(g)):
            self.publisher(key, express=True)
        return stream

    def _idle_since(self, stream: GearboxStream) -> float:
        return stream.seen_at if stream.seen_at is not None else 0.0

    def _make_room(self, now: float) -> bool:
        """At max_gearboxes: evict the gearbox idle longest if it has been idle evict_after; whether
        there is now room for one more."""
        if now < self._evictable_at:
            return False  # cheap under a flood of new ids: nothing can have become evictable yet
        oldest = min(self.streams.values(), key=self._idle_since)
        idle_since = self._idle_since(oldest)
        if now - idle_since < self.config.evict_after:
            self._evictable_at = idle_since + self.config.evict_after
            return False
        self.evict(oldest, f"no accel for {now - idle_since:.0f} s, its place taken by a new gearbox")
        return True

    def _say_refusals(self, gearbox: str) -> None:
        now = time.monotonic()
        if now - self._refusals_said >= 10.0:
            self._refusals_said = now
            self._say(f"refusing {gearbox!r} and any other new gearbox: {len(self.streams)} watched "
                      f"(max_gearboxes {self.config.max_gearboxes}); "
                      f"{self.node_counters['gearboxes_refused']} messages refused so far")

    def evict(self, stream: GearboxStream, why: str) -> None:
        """Stop watching a gearbox: its state saved (if it made a window), its keys and publishers
        released. Data that comes again makes it anew (restored from the saved state)."""
        g = stream.gearbox
        if stream.pending:
            self.process(stream)
        self.save(stream)
        del self.streams[g]
        index = self._order.index(g)
        self._order.pop(index)
        if index <= self._cursor:
            self._cursor -= 1
        self._outbox = [item for item in self._outbox if item[0] is not stream]
        prefix = f"{keys.ROOT}/{g}/"
        for key in [k for k in self._routes if k.startswith(prefix)]:
            del self._routes[key]
        for key in [k for k in self._publishers if k.startswith(prefix)]:
            with contextlib.suppress(Exception):
                self._publishers.pop(key).undeclare()
        for key_expr in stream.declared:
            with contextlib.suppress(Exception):
                self.session.undeclare(key_expr)
        self.node_counters["gearboxes_evicted"] += 1
        self._say(f"{g}: dropped ({why})")

    def evict_idle(self, now: float) -> None:
        """Drop the gearboxes that never made a window and have sent nothing for evict_after (one
        chunk of a junk id, say): they hold memory and publishers and will not come back."""
        if now < self._evictable_at:
            return
        for stream in list(self.streams.values()):
            if stream.counters["windows"] == 0 and now - self._idle_since(stream) >= self.config.evict_after:
                self.evict(stream, f"no accel for {now - self._idle_since(stream):.0f} s and no window ever")
        if self.streams:
            self._evictable_at = min(map(self._idle_since, self.streams.values())) + self.config.evict_after

    def restore_saved(self, now: float) -> list[str]:
        """At start: the stream of every gearbox this node watches that has a saved state, as if its
        sensor had been heard at ``now``, so that one whose sensor never comes back is reported
        stale by the watchdog like any other. Returns the gearboxes restored."""
        d = self.config.state_dir
        if d is None:
            return []
        watched = zenoh.KeyExpr(keys.state(self.config.gearbox))
        restored = []

        def modified(path: Path) -> float:
            try:
                return path.stat().st_mtime
            except OSError:
                return 0.0

        # The most recently saved first, and no more than the node watches at once.
        for path in sorted(d.glob(f"*{STATE_SUFFIX}"), key=modified, reverse=True):
            if len(self.streams) >= self.config.max_gearboxes:
                break
            gearbox = path.name[: -len(STATE_SUFFIX)]
            try:
                if not watched.intersects(zenoh.KeyExpr(keys.state(keys.check_gearbox_id(gearbox)))):
                    continue
            except ValueError:  # a file name that is no gearbox id
                continue
            stream = self.stream(gearbox)
            # A source that said it stopped before this node went down ended its stream on purpose.
            if stream is not None and stream.heard_at is None and not stream.source_stopped:
                stream.heard_at = now
                restored.append(gearbox)
        return restored

    def publisher(self, key: str, express: bool = False):
        pub = self._publishers.get(key)
        if pub is None:
            # Block rather than drop: every consumer (recorder, alarm tools) sees every message, and
            # the slowest one paces the chain instead of losing data; express skips batching delays.
            pub = self._publishers[key] = self.session.declare_publisher(
                key, encoding=zenoh.Encoding.APPLICATION_JSON, congestion_control=zenoh.CongestionControl.BLOCK,
                reliability=zenoh.Reliability.RELIABLE, express=express,
            )
        return pub

    def route(self, key: str) -> tuple[str, GearboxStream] | None:
        """What a key is: ("accel" | "tach" | "status", its gearbox's stream), or None to ignore it.
        A gearbox seen first by its accel or tach gets its stream here; a status alone does not."""
        route = self._routes.get(key)
        if route is not None or key in self._routes:
            return route
        topic_start = key.rfind("/")
        topic, gearbox = key[topic_start + 1:], key[len(keys.ROOT) + 1:topic_start]
        if topic == "status":
            stream = self.streams.get(gearbox)
        elif topic in ("accel", "tach"):
            stream = self.stream(gearbox)
        else:
            stream = route = None  # another node's output on a watched key
        if stream is not None:
            route = (topic, stream)
        elif topic in ("status", "accel", "tach"):
            return None  # not remembered: the gearbox may appear later, or its id is invalid
        if len(self._routes) < MAX_ROUTES:
            self._routes[key] = route
        return route

    def take(self, batch: list[tuple[str, bytes]], now: float) -> None:
        """Handle a batch of (key, payload) samples in arrival order, ``now`` the node's monotonic
        clock when it was taken; a gearbox whose window completes is processed at once."""
        # Once per batch: an infinite sample makes the finiteness check's dot product warn.
        with np.errstate(invalid="ignore"):
            for key, payload in batch:
                route = self.route(key)
                if route is None:
                    continue
                topic, stream = route
                if topic == "accel":
                    stream.heard(now)
                    stream.accept_accel(payload)
                    if stream.due():
                        self.process(stream)
                elif topic == "tach":
                    stream.accept_tach(payload)
                elif stream.accept_status(payload):
                    # The stream ended on purpose: what the monitor still holds (a derived tach's
                    # delay) is windowed now, as analyze does at the end of its input.
                    self.process(stream, final=True)
                    self.save(stream)  # a restart must know the silence that follows is no fault

    def publish(self, stream: GearboxStream, messages) -> None:
        """Alarms (and a changed sensor-fault status) at once; features and chart points into the
        outbox, which :meth:`send` empties at the end of the loop turn."""
        g = stream.gearbox
        outbox = self._outbox
        transitions = False
        for topic, chart, message in messages:
            if topic == "alarm":
                self.publisher(keys.alarm(g), express=True).put(message.model_dump_json())
                transitions = True
            elif topic == "feature":
                outbox.append((stream, self.publisher(keys.feature(g)), message))
            elif topic == "chart":
                outbox.append((stream, self.publisher(keys.chart(g, chart)), message))
            elif topic == "baseline":
                self.baseline_learned(stream, message)
        if transitions:
            # Saved at once, with the charts that made them: a monitor killed now and restarted
            # knows which alarms are already out and does not raise them again.
            self.save(stream)
        if stream.fault_changed:
            self.publish_status(stream)

    def send(self) -> None:
        """Build and put the features and chart points of the turn, back to back: off the alarms'
        path, and one wake-up of zenoh's transmit thread for all of them instead of one per window."""
        outbox, self._outbox = self._outbox, []
        for stream, publisher, build in outbox:
            try:
                publisher.put(build().model_dump_json())
            except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
                self.failed(stream, exc)

    def baseline_learned(self, stream: GearboxStream, event) -> None:
        if event.baseline is None:
            self._say(f"{stream.gearbox}: phase I failed ({event.missing}); learning again")
            return
        b = event.baseline
        self._grown_at = time.monotonic()  # the charts, and the modules the design imported
        self._say(f"{stream.gearbox}: baseline learned at window {event.window_index}: "
                  + ", ".join(f"{n} mu0 {f.mu0:.6g} sigma {f.sigma:.4g}" for n, f in b.features.items()))
        paths = self._paths(stream.gearbox)
        if paths is not None:
            self._write(paths[1], b.model_dump_json(indent=2))
            stream.next_save = 0.0  # the state too, at the next housekeeping turn

    def housekeeping(self, now: float, budget: int = 4) -> None:
        """Status and state saves, a few gearboxes per loop turn: each gearbox every status_period /
        save_period, spread over time, so that hundreds of gearboxes never stall the loop at once."""
        order = self._order
        for _ in range(min(budget, len(order))):
            self._cursor = (self._cursor + 1) % len(order)
            stream = self.streams[order[self._cursor]]
            try:
                if now >= stream.next_status:
                    stream.next_status = now + self.config.status_period
                    self.publish_status(stream)
                if now >= stream.next_save:
                    stream.next_save = now + self.config.save_period
                    if stream.pending:
                        self.process(stream)
                    self.save(stream)
            except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
                self.failed(stream, exc)

    def freeze(self, now: float) -> None:
        """Move the long-lived objects out of the garbage collector's sight once they stop growing
        (a second after the last new gearbox or baseline): a full collection then scans only what
        the loop allocates, instead of pausing it for 25-55 ms over every module, gearbox and chart
        (measured on the 2-core machine of docs/benchmarks.md). Cheap, and only the cyclic garbage
        alive at that moment is never reclaimed."""
        if self._grown_at is not None and now - self._grown_at >= 1.0:
            gc.freeze()
            self._grown_at = None

    def process(self, stream: GearboxStream, final: bool = False) -> None:
        """Push a gearbox's pending samples (``final``: and all it holds, the stream has ended) and
        publish what comes out."""
        try:
            self.publish(stream, stream.flush(final))
        except Exception as exc:  # noqa: BLE001 - a node never dies on one gearbox's data
            self.failed(stream, exc)

    def flush_all(self) -> None:
        """Push every gearbox's pending samples (before saving or answering the state)."""
        for stream in self.streams.values():
            if stream.pending:
                self.process(stream)

    def failed(self, stream: GearboxStream, exc: Exception) -> None:
        """An unexpected error while processing one gearbox: reported as a fault, the node goes on."""
        import traceback

        traceback.print_exc(file=sys.stderr)
        stream.counters["errors"] = stream.counters.get("errors", 0) + 1
        stream.reject("internal", f"internal error: {type(exc).__name__}: {exc}")
        try:
            self.publish_status(stream)
        except Exception:  # noqa: BLE001 - the status itself may be what failed
            traceback.print_exc(file=sys.stderr)

    def watch(self, now: float) -> None:
        """The stale-data watchdog: a status at once for every gearbox whose sensor just went silent."""
        for stream in self.streams.values():
            if stream.check_silence(now, self.config.stale_after):
                self._say(f"{stream.gearbox}: no accel for {self.config.stale_after:g} s (stale)")
                self.publish_status(stream)

    def publish_status(self, stream: GearboxStream) -> None:
        faults = [] if self.save_error is None else [self.save_error]
        status = stream.status(self.node_counters, faults)
        self.publisher(keys.status(stream.gearbox), express=True).put(status.model_dump_json())

    def save(self, stream: GearboxStream) -> None:
        """Save a gearbox's state, once it has made a window (a gearbox seen for one chunk leaves
        no file behind to slow every restart)."""
        paths = self._paths(stream.gearbox)
        if paths is not None and stream.counters["windows"] > 0:
            self._write(paths[0], stream.state().model_dump_json())

    def _write(self, path: Path, text: str) -> None:
        """Write a state or baseline file. A failure (a full, read-only or vanished state dir) is
        the node's fault, not the data's: said once on stderr and in every status (node_faults,
        counter save_errors) until a save succeeds again; monitoring and alarms go on."""
        try:
            _atomic_write(path, text)
        except OSError as exc:
            self.node_counters["save_errors"] += 1
            error = f"state not saved: cannot write {path}: {exc.strerror or exc}"
            if self.save_error is None:
                self._say(f"{error} (monitoring goes on; said once until a save succeeds)")
                self.save_error = error
                for stream in self.streams.values():
                    stream.next_status = 0.0  # every gearbox's status says so at once
            return
        if self.save_error is not None:
            self._say(f"state saved again ({path}) after {self.node_counters['save_errors']} failed writes")
            self.save_error = None
            for stream in self.streams.values():
                stream.next_status = 0.0

    def answer(self, query) -> None:
        """Reply to a state query with every watched gearbox it names."""
        asked = query.key_expr
        for gearbox, stream in self.streams.items():
            key = keys.state(gearbox)
            if asked.intersects(zenoh.KeyExpr(key)):
                query.reply(key, stream.state().model_dump_json(), encoding=zenoh.Encoding.APPLICATION_JSON)


def main(config: MonitorNodeConfig, stop: threading.Event | None = None) -> int:
    stop = stop or threading.Event()
    node = node_id("monitor")
    pattern = config.gearbox
    with open_session(config.zenoh()) as session:
        monitor = MonitorNode(config, session, node)
        monitor.restore_saved(time.monotonic())  # a saved gearbox that never returns goes stale too
        # One subscriber for accel and tach keeps their arrival order (a block's tach before its samples).
        inbox = session.declare_subscriber(
            f"{keys.ROOT}/{pattern}/*", zenoh.handlers.FifoChannel(INBOX), allowed_origin=zenoh.Locality.REMOTE
        )
        queries = session.declare_queryable(keys.state(pattern), zenoh.handlers.FifoChannel(64))
        # Declared last: whoever sees the token finds the subscriber and the queryable already there.
        token = session.liveliness().declare_token(keys.node_token("monitor", node))
        monitor._say(f"watching {keys.accel(pattern)}")
        gc.collect()
        gc.freeze()  # the modules and the session: see MonitorNode.freeze
        next_watch = 0.0
        while not stop.is_set():
            batch = []
            for _ in range(BATCH):
                sample = inbox.try_recv()
                if sample is None:
                    break
                batch.append((str(sample.key_expr), sample.payload.to_bytes()))
            now = time.monotonic()
            if batch:
                monitor.take(batch, now)
            while (query := queries.try_recv()) is not None:
                monitor.flush_all()
                monitor.answer(query)
            monitor.housekeeping(now)
            if now >= next_watch:
                monitor.watch(now)
                monitor.evict_idle(now)
                monitor.freeze(now)
                next_watch = now + min(0.25, config.stale_after / 4)
            monitor.send()
            if not batch:
                time.sleep(0.0005)
        monitor.flush_all()
        monitor.send()
        for stream in monitor.streams.values():
            monitor.save(stream)
            monitor.publish_status(stream)
        refused = {k: v for k, v in monitor.node_counters.items() if v}
        monitor._say(
            "stopped; " + ", ".join(f"{g}: {s.counters['windows']} windows, {s.counters['alarms']} alarms"
                                    for g, s in monitor.streams.items())
            + (f"; node: {', '.join(f'{k} {v}' for k, v in refused.items())}" if refused else "")
        )
        queries.undeclare()
        inbox.undeclare()
        token.undeclare()
    return 0


def run(args) -> int:
    config = load(MonitorNodeConfig, args, "monitor")
    check_state_dir(config.state_dir)  # before any connection: a bad one is a usage error at once
    return main(config, stop_event_on_signals())
