"""Gearmon messages -> Rerun log calls: one RerunView per recording stream, live or offline.

Shows, per gearbox: the raw acceleration as a min/max envelope (the trace's range stays true), the
feature of each window, every control chart with its centre line, limits and out-of-control points,
the alarms as a text log, the latest spectrum with mesh harmonics and sidebands marked, the
baseline, node status, and how many messages the viewer itself dropped. Entity paths are
services.viewer.entities', the blueprint services.viewer.layout's.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import rerun as rr
from pydantic import ValidationError

# Imported here, not at the first spectrum: scipy.signal takes about a second to import, a stall
# that would fill the inbox with the first second of data.
from diagnostics.spectrum import mesh_spectrum
from schemas import accel_chunk, keys
from schemas.messages import Alarm, ChartPoint, FeatureSample, MonitorState, NodeStatus, Tach
from services.settings import ViewConfig
from services.viewer.entities import FLEET_OVERVIEW, SENSOR_TIME, WINDOW, GearboxPaths, dropped_path
from services.viewer.envelope import EnvelopeDecimator
from services.viewer.layout import (
    COLOR_CL,
    COLOR_HARMONIC,
    COLOR_LIMIT,
    COLOR_OUT_OF_CONTROL,
    COLOR_SIDEBAND,
    COLOR_SPECTRUM,
    COLOR_STATISTIC,
    COLOR_TRACE,
    blueprint,
)
from services.viewer.markdown import baseline_markdown, condition_markdown, fleet_markdown
from services.viewer.state import GearboxState


@dataclass
class ViewResult:
    """What a view run did: counts for the caller and for tests."""

    logged: dict[str, int]
    rejected: dict[str, int]
    accepted: dict[str, int]
    dropped: dict[str, int]
    gearboxes: list[str]
    sinks: list[str]
    last_rejection: dict[str, str] = field(default_factory=dict)


class RerunView:
    """Turns gearmon messages into Rerun log calls on one recording stream.

    Single-threaded, fed by :meth:`handle` with (key, payload) pairs whether they come live from
    Zenoh or from an MCAP file: one code path for both. Bad payloads are counted in ``rejected``
    and never raise.
    """

    def __init__(self, recording, config: ViewConfig, *, query_state=None, own_node: str | None = None):
        self.recording = recording
        self.config = config
        self.query_state = query_state  # callable(gearbox) -> MonitorState | None, or None offline
        self.own_node = own_node
        self.rejected: dict[str, int] = {}
        self.last_rejection: dict[str, str] = {}  # topic -> why its last payload was rejected
        self.logged: dict[str, int] = {}
        self._gearboxes: dict[str, GearboxState] = {}
        self._layout_sent: tuple[dict[str, list[str]], frozenset[str]] | None = None
        self._latest_t = 0.0

    # ----------------------------------------------------------------- dispatch

    def handle(self, key: str, payload: bytes) -> None:
        try:
            gearbox = keys.gearbox_of(key)
            topic = keys.topic_of(key)
        except ValueError:
            self.reject("key")
            return
        if gearbox == "node":
            return
        handler = self._HANDLERS.get(topic)
        if handler is None:
            return
        fresh = gearbox not in self._gearboxes
        try:
            keys.check_gearbox_id(gearbox)
            g = self._gearboxes.get(gearbox) or self._register(gearbox)
            handler(self, g, payload)
        except (ValidationError, ValueError, KeyError, TypeError) as exc:
            if fresh:  # a gearbox is one whose message was accepted: junk ids add no tab, no layout
                self._gearboxes.pop(gearbox, None)
            self.reject(topic, exc)
            return
        if fresh:
            self._announce(g)
        self.logged[topic] = self.logged.get(topic, 0) + 1

    def reject(self, what: str, exc: Exception | None = None) -> None:
        """Count a payload of ``what`` that could not be shown (and why, if ``exc`` says)."""
        self.rejected[what] = self.rejected.get(what, 0) + 1
        if exc is not None:
            self.last_rejection[what] = f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"

    def _register(self, gearbox: str) -> GearboxState:
        g = self._gearboxes[gearbox] = GearboxState(GearboxPaths(gearbox), EnvelopeDecimator(self.config.envelope))
        return g

    def _announce(self, g: GearboxState) -> None:
        """Its styles and a layout with its tab: once, when its first message was accepted."""
        self._log_styles(g)
        self._send_layout()

    def _gearbox(self, gearbox: str) -> GearboxState:
        g = self._gearboxes.get(gearbox)
        if g is None:
            g = self._register(gearbox)
            self._announce(g)
        return g

    # ----------------------------------------------------------------- layout

    def layout(self) -> dict[str, list[str]]:
        return {name: sorted(g.charts) for name, g in self._gearboxes.items()}

    def _send_layout(self) -> None:
        layout = self.layout()
        orders = frozenset(name for name, g in self._gearboxes.items() if g.shaft_hz is not None)
        if (layout, orders) != self._layout_sent:
            self.recording.send_blueprint(
                blueprint(layout, trace_seconds=self.config.trace_seconds, orders=orders),
                make_active=True, make_default=True,
            )
            self._layout_sent = (layout, orders)
            self._log_fleet()

    def _log_styles(self, g: GearboxState) -> None:
        p, rec = g.paths, self.recording
        rec.log(p.accel_max, rr.SeriesLines(colors=[COLOR_TRACE], names="max"), static=True)
        rec.log(p.accel_min, rr.SeriesLines(colors=[COLOR_TRACE], names="min"), static=True)

    def _log_chart_styles(self, g: GearboxState, chart: str) -> None:
        line = g.paths.chart_line
        rec = self.recording
        rec.log(line(chart, "statistic"), rr.SeriesLines(colors=[COLOR_STATISTIC], names=chart), static=True)
        rec.log(line(chart, "cl"), rr.SeriesLines(colors=[COLOR_CL], names="CL"), static=True)
        rec.log(line(chart, "ucl"), rr.SeriesLines(colors=[COLOR_LIMIT], names="UCL"), static=True)
        rec.log(line(chart, "lcl"), rr.SeriesLines(colors=[COLOR_LIMIT], names="LCL"), static=True)
        rec.log(
            line(chart, "out_of_control"),
            rr.SeriesPoints(colors=[COLOR_OUT_OF_CONTROL], markers="cross", marker_sizes=3.0, names="out of control"),
            static=True,
        )

    # ----------------------------------------------------------------- messages

    def _on_accel(self, g: GearboxState, payload: bytes) -> None:
        chunk = accel_chunk.decode(payload)
        fs = chunk.sample_rate
        if g.sample_rate is not None and g.sample_rate != fs:
            self._flush_envelope(g)
        g.sample_rate = fs
        # Sensor time of sample index i, from the latest chunk's own (index, time) pair.
        g.time_offset = chunk.sensor_time_s - chunk.first_index / fs
        env = g.envelope.push(chunk.first_index, chunk.samples)
        if len(env):
            g.add_trace(env)
            if g.trace_span >= self.config.envelope_batch:
                self._send_trace(g)
        end_t = g.time_of(chunk.first_index + chunk.samples.size)
        self._note_time(g, end_t)
        n = self.config.spectrum_samples(g.sample_rate)
        g.keep_recent(chunk.first_index, chunk.samples, n)
        if g.recent is not None and g.recent.size == n and end_t >= g.next_spectrum_t:
            g.next_spectrum_t = end_t + self.config.spectrum_period
            try:
                self._log_spectrum(g, end_t)
            except ValueError as exc:  # e.g. harmonics above Nyquist for this sample rate: no spectrum
                self.reject("spectrum", exc)

    def _send_trace(self, g: GearboxState) -> None:
        """One column per series for all pending envelope points (not one log call per point)."""
        trace = g.take_trace()
        if trace is None:
            return
        times, low, high = trace
        index = [rr.TimeColumn(SENSOR_TIME, duration=times)]
        rec = self.recording
        rec.send_columns(g.paths.accel_max, indexes=index, columns=rr.Scalars.columns(scalars=high))
        rec.send_columns(g.paths.accel_min, indexes=index, columns=rr.Scalars.columns(scalars=low))

    def _log_spectrum(self, g: GearboxState, t: float) -> None:
        cfg = self.config
        geometry = cfg.geometry(sample_rate=g.sample_rate)
        shaft_hz = g.shaft_hz or geometry.shaft_hz
        spec = mesh_spectrum(
            g.recent, g.sample_rate, shaft_hz, geometry.teeth, harmonics=cfg.harmonics, sidebands=cfg.sidebands
        )
        # Up to half a mesh order above the last harmonic shown: the rest is noise floor.
        shown = spec.frequencies <= (cfg.harmonics + 0.5) * spec.mesh_hz
        freqs, amp = spec.frequencies[shown], spec.amplitudes[shown]
        harmonics, sidebands = mesh_line_bars(spec, freqs.size)
        rec = self.recording
        self._at(t)
        widths = np.full(freqs.size, spec.resolution_hz, dtype=np.float32)  # bars touch: one per bin
        if g.shaft_hz is not None:  # a tach: orders of the measured shaft speed (the view's x axis says so)
            freqs, widths = freqs / g.shaft_hz, (widths / g.shaft_hz).astype(np.float32)
        rec.log(g.paths.spectrum_magnitude, rr.BarChart(amp, abscissa=freqs, widths=widths, color=COLOR_SPECTRUM))
        rec.log(g.paths.spectrum_harmonics, rr.BarChart(harmonics, abscissa=freqs, widths=widths, color=COLOR_HARMONIC))
        rec.log(g.paths.spectrum_sidebands, rr.BarChart(sidebands, abscissa=freqs, widths=widths, color=COLOR_SIDEBAND))

    def _on_tach(self, g: GearboxState, payload: bytes) -> None:
        msg = Tach.model_validate_json(payload)
        first = g.shaft_hz is None
        speed = g.tach.push(msg.block_start_index, msg.block_end_index, msg.pulse_indices, msg.sample_rate)
        if first and speed is not None:  # its spectrum is in orders from now on
            self._send_layout()

    def _on_feature(self, g: GearboxState, payload: bytes) -> None:
        msg = FeatureSample.model_validate_json(payload)
        self._at(msg.window_end_s, msg.window_index)
        for name, value in msg.values.items():
            rec_value = math.nan if value is None else float(value)
            self.recording.log(g.paths.feature(name), rr.Scalars(rec_value))
        self._note_time(g, msg.window_end_s)
        if msg.phase != g.phase:
            g.phase = msg.phase
            self._log_condition(g)
        if msg.phase == "monitoring":
            self._ensure_baseline(g)

    def _on_chart(self, g: GearboxState, payload: bytes) -> None:
        msg = ChartPoint.model_validate_json(payload)
        if msg.chart not in g.charts:
            g.charts.add(msg.chart)
            self._log_chart_styles(g, msg.chart)
            self._send_layout()
            g.alarms.setdefault(msg.chart, None)
            self._at(msg.window_end_s, msg.window_index)
            self._log_condition(g)
        line = g.paths.chart_line
        rec = self.recording
        self._at(msg.window_end_s, msg.window_index)
        rec.log(line(msg.chart, "statistic"), rr.Scalars(msg.statistic))
        rec.log(line(msg.chart, "cl"), rr.Scalars(msg.cl))
        rec.log(line(msg.chart, "ucl"), rr.Scalars(msg.ucl))
        if msg.lcl is not None:  # an upper one-sided chart has none
            rec.log(line(msg.chart, "lcl"), rr.Scalars(msg.lcl))
        if msg.out_of_control:
            rec.log(line(msg.chart, "out_of_control"), rr.Scalars(msg.statistic))
        self._note_time(g, msg.window_end_s)
        self._ensure_baseline(g)

    def _on_alarm(self, g: GearboxState, payload: bytes) -> None:
        msg = Alarm.model_validate_json(payload)
        self._at(msg.window_end_s, msg.window_index)
        level = rr.TextLogLevel.ERROR if msg.severity == "alarm" else rr.TextLogLevel.WARN
        self.recording.log(g.paths.alarms, rr.TextLog(msg.line(), level=level))
        self._note_time(g, msg.window_end_s)
        g.alarms[msg.chart] = msg
        self._log_condition(g)

    def _log_condition(self, g: GearboxState) -> None:
        """The gearbox's condition at the current time: on each change, so scrubbing back shows it."""
        self.recording.log(g.paths.condition, rr.TextDocument(condition_markdown(g.paths.gearbox, g.phase, g.alarms),
                                                              media_type="text/markdown"))
        self._log_fleet()

    def _log_fleet(self) -> None:
        """The fleet overview, at the current time, whenever a gearbox's state changes."""
        rows = [(name, g.phase, g.alarms, g.sensor_faults()) for name, g in self._gearboxes.items()]
        self.recording.log(FLEET_OVERVIEW, rr.TextDocument(fleet_markdown(rows), media_type="text/markdown"))

    def _on_status(self, g: GearboxState, payload: bytes) -> None:
        msg = NodeStatus.model_validate_json(payload)
        if msg.node == self.own_node:
            return
        # Status is periodic; only what changed is worth a line.
        summary = (msg.state, msg.sensor_fault, tuple(msg.faults))
        if g.status_seen.get(msg.node) == summary:
            return
        g.status_seen[msg.node] = summary
        self._at(g.last_t)
        had_fault = bool(g.faults)
        if msg.sensor_fault:
            g.faults[msg.node] = list(msg.faults) or ["sensor fault"]
        else:
            g.faults.pop(msg.node, None)
        if bool(g.faults) != had_fault or msg.sensor_fault:
            self._log_fleet()
        text = f"{msg.node} ({msg.role}): {msg.state}"
        if msg.sensor_fault:
            text += " · SENSOR FAULT: " + "; ".join(msg.faults)
        level = rr.TextLogLevel.WARN if msg.sensor_fault else rr.TextLogLevel.INFO
        self.recording.log(g.paths.status, rr.TextLog(text, level=level))

    def _on_state(self, g: GearboxState, payload: bytes) -> None:
        self.log_state(g.paths.gearbox, MonitorState.model_validate_json(payload))

    _HANDLERS = {
        "accel": _on_accel,
        "tach": _on_tach,
        "feature": _on_feature,
        "chart": _on_chart,
        "alarm": _on_alarm,
        "status": _on_status,
        "state": _on_state,
    }

    # ----------------------------------------------------------------- baseline

    def _ensure_baseline(self, g: GearboxState) -> None:
        if g.baseline_logged or self.query_state is None:
            return
        now = time.monotonic()
        if now < g.next_state_query:
            return
        # A monitor that does not answer must not stall the view: ask again later, not at once.
        g.next_state_query = now + self.config.state_retry
        state = self.query_state(g.paths.gearbox)
        if state is not None:
            self.log_state(g.paths.gearbox, state)

    def log_state(self, gearbox: str, state: MonitorState) -> None:
        """Log the baseline of a monitor's state (static: the limits in force)."""
        g = self._gearbox(gearbox)
        if state.baseline is None:
            return
        self.recording.log(
            g.paths.baseline, rr.TextDocument(baseline_markdown(state.baseline), media_type="text/markdown"),
            static=True,
        )
        g.baseline_logged = True

    # ----------------------------------------------------------------- time, drops, end

    def _at(self, sensor_t: float, window: int | None = None) -> None:
        rec = self.recording
        rec.reset_time()  # no timeline of the previous message leaks into this one
        rec.set_time(SENSOR_TIME, duration=sensor_t)
        if window is not None:
            rec.set_time(WINDOW, sequence=window)

    def _note_time(self, g: GearboxState, t: float) -> None:
        g.note_time(t)
        self._latest_t = max(self._latest_t, t)

    def log_counts(self, dropped: dict[str, int]) -> None:
        """The viewer's own drops (and rejected payloads), cumulative, at the latest sensor time."""
        rec = self.recording
        self._at(self._latest_t)
        for lane, n in dropped.items():
            rec.log(dropped_path(lane), rr.Scalars(float(n)))
        rec.log(dropped_path("rejected"), rr.Scalars(float(sum(self.rejected.values()))))

    def result(self, sinks: list[str], accepted: dict[str, int] | None = None,
               dropped: dict[str, int] | None = None) -> ViewResult:
        """What this view did, with the inbox's counts (none offline) and the sinks it wrote to."""
        return ViewResult(dict(self.logged), dict(self.rejected), dict(accepted or {}), dict(dropped or {}),
                          sorted(self.layout()), list(sinks), dict(self.last_rejection))

    def finish(self) -> None:
        """Emit what is still pending (the envelope's partial bucket and unsent points)."""
        for g in self._gearboxes.values():
            self._flush_envelope(g)

    def _flush_envelope(self, g: GearboxState) -> None:
        env = g.envelope.flush()
        if g.sample_rate:
            g.add_trace(env)
        self._send_trace(g)


def mesh_line_bars(spec, n_bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Two bar arrays over the first ``n_bins`` bins of ``spec``: the amplitude at each harmonic's
    bin and at each sideband's bin (as diagnostics.spectrum found them), zero elsewhere."""
    harmonics = np.zeros(n_bins)
    sidebands = np.zeros(n_bins)
    df = spec.resolution_hz
    for h in spec.harmonics:
        k = int(round(h.frequency / df))
        if k < n_bins:
            harmonics[k] = h.amplitude
        for sb in h.sidebands:
            k = int(round(sb.frequency / df))
            if k < n_bins:
                sidebands[k] = sb.amplitude
    return harmonics, sidebands
