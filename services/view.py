"""Live view of gearmon in Rerun: from Zenoh, or offline from a recorded MCAP file.

Shows, per gearbox: the raw acceleration as a min/max envelope (the trace's range stays true), the
feature of each window, every control chart with its centre line, limits and out-of-control points,
the alarms as a text log, the latest spectrum with mesh harmonics and sidebands marked, the
baseline, node status, and how many messages the viewer itself dropped.

The viewer never slows the pipeline: the Zenoh callback only puts messages on a bounded queue and
drops (and counts) what does not fit; all decoding and logging happens on the viewer's own loop.

Where the data goes (pick one live sink; --save may be added to any of them):
  --spawn              start a native Rerun viewer (on 127.0.0.1) and stream to it (the default)
  --serve-web          serve the web viewer and a gRPC server, both bound to 127.0.0.1
  --connect URL        stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy
                       (a --connect value without '://' is a Zenoh endpoint, as for every node)
  --save FILE.rrd      write a Rerun recording file (headless)

examples:
  gearmon view --gearbox 'gb-*'
  gearmon view --save live.rrd
  gearmon view --serve-web --web-port 9090
  gearmon view run.mcap --save run.rrd
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import rerun as rr
from pydantic import Field, ValidationError, field_validator, model_validator

# Imported here, not at the first spectrum: scipy.signal takes about a second to import, a stall
# that would fill the inbox with the first second of data.
from diagnostics.spectrum import mesh_spectrum
from schemas import accel_chunk, keys
from schemas.geometry import GeometrySettings
from schemas.messages import Alarm, ChartPoint, FeatureSample, MonitorState, NodeStatus, Tach
from services.config import NodeConfig
from services.rerun_layout import (
    COLOR_CL,
    COLOR_HARMONIC,
    COLOR_LIMIT,
    COLOR_OUT_OF_CONTROL,
    COLOR_SIDEBAND,
    COLOR_SPECTRUM,
    COLOR_STATISTIC,
    COLOR_TRACE,
    SENSOR_TIME,
    WINDOW,
    FLEET_OVERVIEW,
    EnvelopeDecimator,
    GearboxPaths,
    blueprint,
    dropped_path,
)

APPLICATION_ID = "gearmon"
RERUN_SCHEMES = ("rerun://", "rerun+http://", "rerun+https://")
# Lanes of the inbox, in the order the viewer serves them: the rare messages that matter (alarms,
# chart points) are never starved by the raw stream (acceleration and tach), the first thing to drop.
LANES = ("events", "raw")


# When the view only writes a file (no viewer waiting for the latest data), it sends the envelope
# and lets Rerun's batcher collect rows in large chunks: fewer, bigger chunks make a much smaller
# .rrd (each chunk carries its own Arrow schema) that loads faster; docs/benchmarks.md, ## view.
LIVE_TRACE_BATCH = 0.1
FILE_TRACE_BATCH = 10.0


def file_batcher():
    """Rerun's chunk batcher for a file-only view: flushed every 10 s of wall time or 8 MiB."""
    return rr.ChunkBatcherConfig(flush_tick=10.0, flush_num_bytes=8 << 20, flush_num_rows=1 << 20)


class ViewConfig(NodeConfig, GeometrySettings):
    """Settings of `gearmon view`."""

    gearbox: str = Field("*", description="gearbox id or pattern (gb-*, *)")
    sink: Literal["spawn", "serve-web", "connect", "none"] = "spawn"
    url: str | None = Field(None, description="Rerun gRPC URL for sink 'connect'")
    save: Path | None = Field(None, description="also write everything to this .rrd file")
    footer: bool = Field(
        True, description="end the .rrd with Rerun's chunk manifest (its memory grows with the run; "
        "turn off for runs of many hours, `rerun rrd optimize` adds it afterwards)",
    )
    web_port: int = Field(9090, ge=0, le=65535)
    grpc_port: int = Field(9876, ge=0, le=65535)
    envelope: int = Field(50, ge=1, description="samples per min/max point of the raw trace")
    spectrum_window: int | None = Field(
        None, ge=16, description="samples in the spectrum's FFT (default the geometry's window)"
    )
    spectrum_period: float = Field(0.5, gt=0.0, description="sensor seconds between spectra")
    harmonics: int = Field(4, ge=1, description="mesh harmonics marked in the spectrum")
    sidebands: int = Field(3, ge=0, description="sidebands marked on each side of each harmonic")
    trace_seconds: float = Field(1.0, gt=0.0, description="sensor seconds of raw trace on screen")
    trace_batch: float | None = Field(
        None, ge=0.0, description="sensor seconds of envelope sent in one column (default: 0.1 with a viewer, "
        f"{FILE_TRACE_BATCH:g} when only writing a file)",
    )
    queue_raw: int = Field(1024, ge=1, description="acceleration and tach messages the inbox holds before dropping")
    queue_events: int = Field(8192, ge=1, description="other messages the inbox holds before dropping")
    state_timeout: float = Field(1.0, ge=0.0, description="seconds to wait for a monitor's state (baseline)")
    state_retry: float = Field(2.0, gt=0.0, description="wall seconds before asking an unanswering monitor again")
    drops_period: float = Field(0.5, gt=0.0, description="wall seconds between drop-count updates")
    status_period: float = Field(1.0, gt=0.0, description="wall seconds between the view's own status messages")
    max_seconds: float | None = Field(None, gt=0.0, description="stop by itself after this long")

    @field_validator("gearbox")
    @classmethod
    def _pattern(cls, v: str) -> str:
        return keys.gearbox_pattern(v)

    @model_validator(mode="after")
    def _sidebands_between_harmonics(self) -> "ViewConfig":
        # Sidebands k f around m f_m reach the next harmonic's at k = teeth / 2.
        teeth = self.geometry().teeth
        if not self.sidebands < teeth / 2:
            raise ValueError(f"sidebands must be below teeth / 2 = {teeth / 2:g}, got {self.sidebands}")
        return self

    @property
    def file_only(self) -> bool:
        """Only a .rrd file is written: no viewer waits for the latest data."""
        return self.sink == "none" and self.save is not None

    @property
    def envelope_batch(self) -> float:
        """Sensor seconds of envelope sent in one column (trace_batch, else by the sinks)."""
        if self.trace_batch is not None:
            return self.trace_batch
        return FILE_TRACE_BATCH if self.file_only else LIVE_TRACE_BATCH

    def spectrum_samples(self, sample_rate: float | None) -> int:
        """Samples per spectrum for a stream of ``sample_rate``: spectrum_window, else the geometry's window."""
        if self.spectrum_window is not None:
            return self.spectrum_window
        return max(16, self.geometry(sample_rate=sample_rate).window)


class Inbox:
    """Bounded, never-blocking hand-over from Zenoh's callback thread to the viewer's loop.

    ``offer`` returns at once: a full lane drops the new item and counts it. ``take`` serves the
    lanes in the order ``sizes`` names them (the view: LANES), so a flood of acceleration cannot
    delay an alarm.
    """

    def __init__(self, sizes: dict[str, int]):
        for lane, size in sizes.items():
            if size < 1:
                raise ValueError(f"queue size of lane {lane!r} must be >= 1, got {size}")
        self.sizes = dict(sizes)
        self._lanes: dict[str, deque] = {lane: deque() for lane in sizes}
        self._ready = threading.Condition()
        self.accepted = {lane: 0 for lane in sizes}
        self.dropped = {lane: 0 for lane in sizes}

    def offer(self, lane: str, item) -> bool:
        with self._ready:
            q = self._lanes[lane]
            if len(q) >= self.sizes[lane]:
                self.dropped[lane] += 1
                return False
            q.append(item)
            self.accepted[lane] += 1
            self._ready.notify()
            return True

    def take(self, timeout: float | None = None):
        """The next item (highest-priority lane first), or None after ``timeout`` seconds."""
        with self._ready:
            if not self._ready.wait_for(self._any, timeout):
                return None
            for q in self._lanes.values():
                if q:
                    return q.popleft()
        return None  # pragma: no cover - wait_for guarantees an item

    def _any(self) -> bool:
        return any(self._lanes.values())

    def __len__(self) -> int:
        with self._ready:
            return sum(len(q) for q in self._lanes.values())


def lane_of(topic: str) -> str:
    return "raw" if topic in ("accel", "tach") else "events"


@dataclass
class _Gearbox:
    """What the viewer keeps per gearbox between messages."""

    paths: GearboxPaths
    envelope: EnvelopeDecimator
    charts: set[str] = field(default_factory=set)
    trace: list = field(default_factory=list)  # envelope points not yet sent: (times, low, high)
    recent: np.ndarray | None = None  # last spectrum_window contiguous samples
    recent_next: int | None = None  # index after recent[-1]
    sample_rate: float | None = None
    time_offset: float = 0.0  # sensor time minus index / sample_rate
    shaft_hz: float | None = None  # measured from the tach pulses
    last_pulse: int | None = None
    tach_next: int | None = None
    next_spectrum_t: float = 0.0
    last_t: float = 0.0
    baseline_logged: bool = False
    next_state_query: float = 0.0  # monotonic time of the next state query allowed
    status_seen: dict[str, tuple] = field(default_factory=dict)
    phase: str | None = None  # 'learning' or 'monitoring', from the features
    alarms: dict[str, Alarm | None] = field(default_factory=dict)  # chart -> its last transition
    faults: dict[str, list[str]] = field(default_factory=dict)  # node -> its sensor faults, while it reports any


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
        self._gearboxes: dict[str, _Gearbox] = {}
        self._layout_sent: tuple[dict[str, list[str]], frozenset[str]] | None = None
        self._latest_t = 0.0

    # ----------------------------------------------------------------- dispatch

    def handle(self, key: str, payload: bytes) -> None:
        try:
            gearbox = keys.gearbox_of(key)
            topic = keys.topic_of(key)
        except ValueError:
            self._reject("key")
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
            self._reject(topic, exc)
            return
        if fresh:
            self._announce(g)
        self.logged[topic] = self.logged.get(topic, 0) + 1

    def _reject(self, what: str, exc: Exception | None = None) -> None:
        self.rejected[what] = self.rejected.get(what, 0) + 1
        if exc is not None:
            self.last_rejection[what] = f"{type(exc).__name__}: {str(exc).splitlines()[0][:200]}"

    def _register(self, gearbox: str) -> _Gearbox:
        g = self._gearboxes[gearbox] = _Gearbox(GearboxPaths(gearbox), EnvelopeDecimator(self.config.envelope))
        return g

    def _announce(self, g: _Gearbox) -> None:
        """Its styles and a layout with its tab: once, when its first message was accepted."""
        self._log_styles(g)
        self._send_layout()

    def _gearbox(self, gearbox: str) -> _Gearbox:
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

    def _log_styles(self, g: _Gearbox) -> None:
        p, rec = g.paths, self.recording
        rec.log(p.accel_max, rr.SeriesLines(colors=[COLOR_TRACE], names="max"), static=True)
        rec.log(p.accel_min, rr.SeriesLines(colors=[COLOR_TRACE], names="min"), static=True)

    def _log_chart_styles(self, g: _Gearbox, chart: str) -> None:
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

    def _on_accel(self, g: _Gearbox, payload: bytes) -> None:
        chunk = accel_chunk.decode(payload)
        fs = chunk.sample_rate
        if g.sample_rate is not None and g.sample_rate != fs:
            self._flush_envelope(g)
        g.sample_rate = fs
        # Sensor time of sample index i, from the latest chunk's own (index, time) pair.
        g.time_offset = chunk.sensor_time_s - chunk.first_index / fs
        t_of = lambda idx: g.time_offset + idx / fs  # noqa: E731
        env = g.envelope.push(chunk.first_index, chunk.samples)
        if len(env):
            g.trace.append((t_of(env.start_index), env.low, env.high))
            if g.trace[-1][0][-1] - g.trace[0][0][0] >= self.config.envelope_batch:
                self._send_trace(g)
        end_t = t_of(chunk.first_index + chunk.samples.size)
        self._note_time(g, end_t)
        self._keep_recent(g, chunk.first_index, chunk.samples)
        if g.recent is not None and g.recent.size == self.config.spectrum_samples(g.sample_rate) and end_t >= g.next_spectrum_t:
            g.next_spectrum_t = end_t + self.config.spectrum_period
            try:
                self._log_spectrum(g, end_t)
            except ValueError as exc:  # e.g. harmonics above Nyquist for this sample rate: no spectrum
                self._reject("spectrum", exc)

    def _send_trace(self, g: _Gearbox) -> None:
        """One column per series for all pending envelope points (not one log call per point)."""
        if not g.trace:
            return
        times = np.concatenate([t for t, _, _ in g.trace])
        low = np.concatenate([lo for _, lo, _ in g.trace])
        high = np.concatenate([hi for _, _, hi in g.trace])
        g.trace.clear()
        index = [rr.TimeColumn(SENSOR_TIME, duration=times)]
        rec = self.recording
        rec.send_columns(g.paths.accel_max, indexes=index, columns=rr.Scalars.columns(scalars=high))
        rec.send_columns(g.paths.accel_min, indexes=index, columns=rr.Scalars.columns(scalars=low))

    def _keep_recent(self, g: _Gearbox, first_index: int, samples: np.ndarray) -> None:
        n = self.config.spectrum_samples(g.sample_rate)
        x = np.asarray(samples, dtype=np.float64)
        if g.recent is None or g.recent_next != first_index:
            g.recent = x[-n:].copy()  # a gap starts the spectrum's window afresh
        else:
            g.recent = np.concatenate([g.recent, x])[-n:]
        g.recent_next = first_index + x.size

    def _log_spectrum(self, g: _Gearbox, t: float) -> None:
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

    def _on_tach(self, g: _Gearbox, payload: bytes) -> None:
        msg = Tach.model_validate_json(payload)
        if msg.block_start_index != g.tach_next:
            g.last_pulse = None  # a missing tach block would read as a revolution twice as long
        g.tach_next = msg.block_end_index
        pulses = ([g.last_pulse] if g.last_pulse is not None else []) + list(msg.pulse_indices)
        if len(pulses) >= 2:
            period = float(np.median(np.diff(pulses)))
            if period > 0:
                first = g.shaft_hz is None
                g.shaft_hz = msg.sample_rate / period
                if first:  # its spectrum is in orders from now on
                    self._send_layout()
        if msg.pulse_indices:
            g.last_pulse = msg.pulse_indices[-1]

    def _on_feature(self, g: _Gearbox, payload: bytes) -> None:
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

    def _on_chart(self, g: _Gearbox, payload: bytes) -> None:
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

    def _on_alarm(self, g: _Gearbox, payload: bytes) -> None:
        msg = Alarm.model_validate_json(payload)
        self._at(msg.window_end_s, msg.window_index)
        level = rr.TextLogLevel.ERROR if msg.severity == "alarm" else rr.TextLogLevel.WARN
        self.recording.log(g.paths.alarms, rr.TextLog(alarm_text(msg), level=level))
        self._note_time(g, msg.window_end_s)
        g.alarms[msg.chart] = msg
        self._log_condition(g)

    def _log_condition(self, g: _Gearbox) -> None:
        """The gearbox's condition at the current time: on each change, so scrubbing back shows it."""
        self.recording.log(g.paths.condition, rr.TextDocument(condition_markdown(g.paths.gearbox, g.phase, g.alarms),
                                                              media_type="text/markdown"))
        self._log_fleet()

    def _log_fleet(self) -> None:
        """The fleet overview, at the current time, whenever a gearbox's state changes."""
        rows = [(name, g.phase, g.alarms, [f for faults in g.faults.values() for f in faults])
                for name, g in self._gearboxes.items()]
        self.recording.log(FLEET_OVERVIEW, rr.TextDocument(fleet_markdown(rows), media_type="text/markdown"))

    def _on_status(self, g: _Gearbox, payload: bytes) -> None:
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

    def _on_state(self, g: _Gearbox, payload: bytes) -> None:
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

    def _ensure_baseline(self, g: _Gearbox) -> None:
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

    def _note_time(self, g: _Gearbox, t: float) -> None:
        g.last_t = max(g.last_t, t)
        self._latest_t = max(self._latest_t, t)

    def log_counts(self, dropped: dict[str, int]) -> None:
        """The viewer's own drops (and rejected payloads), cumulative, at the latest sensor time."""
        rec = self.recording
        self._at(self._latest_t)
        for lane, n in dropped.items():
            rec.log(dropped_path(lane), rr.Scalars(float(n)))
        rec.log(dropped_path("rejected"), rr.Scalars(float(sum(self.rejected.values()))))

    def finish(self) -> None:
        """Emit what is still pending (the envelope's partial bucket and unsent points)."""
        for g in self._gearboxes.values():
            self._flush_envelope(g)

    def _flush_envelope(self, g: _Gearbox) -> None:
        env = g.envelope.flush()
        if len(env) and g.sample_rate:
            g.trace.append((g.time_offset + env.start_index / g.sample_rate, env.low, env.high))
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


def condition_markdown(gearbox: str, phase: str | None, alarms: dict[str, Alarm | None]) -> str:
    """One heading a person can read at a glance (ALARM / in control / learning), then each chart."""
    raised = [a for a in alarms.values() if a is not None and a.transition == "raised"]
    if raised:
        verdict = "ALARM"
    elif phase == "monitoring":
        verdict = "in control"
    elif phase == "learning":
        verdict = "learning the baseline (phase I)"
    else:
        verdict = "waiting for data"
    lines = [f"### {gearbox}: {verdict}", ""]
    if alarms:
        lines += ["| chart | state | since |", "| --- | --- | --- |"]
        for chart in sorted(alarms):
            a = alarms[chart]
            if a is None:
                lines.append(f"| {chart} | in control | |")
            else:
                state = f"ALARM, {a.direction} {'UCL' if a.direction == 'above' else 'LCL'}" if a.transition == "raised" else "in control (cleared)"
                lines.append(f"| {chart} | {state} | window {a.window_index} ({a.window_end_s:.2f} s) |")
    return "\n".join(lines) + "\n"


def _gearbox_state(phase: str | None, alarms: dict[str, Alarm | None], faults: list[str]) -> tuple[int, float, str]:
    """(rank, since, text) of one gearbox for the fleet overview; rank 0 is the worst."""
    raised = sorted((a for a in alarms.values() if a is not None and a.transition == "raised"),
                    key=lambda a: a.window_end_s)
    if raised:
        charts = ", ".join(f"{a.chart} ({a.feature} {a.direction})" for a in raised)
        first = raised[0]
        return 0, first.window_end_s, f"**ALARM** {charts} since {first.window_end_s:.2f} s (window {first.window_index})"
    if faults:
        return 1, 0.0, "**SENSOR FAULT** " + "; ".join(dict.fromkeys(faults))
    if phase == "monitoring":
        return 4, 0.0, "in control"
    if phase == "learning":
        return 3, 0.0, "learning the baseline (phase I)"
    return 2, 0.0, "waiting for data"


def fleet_markdown(rows: list[tuple[str, str | None, dict[str, Alarm | None], list[str]]]) -> str:
    """Every gearbox's state in one table, worst first: alarms (the oldest first), sensor faults,
    no data yet, learning, in control; each row names the tab with the gearbox's own view.
    ``rows``: (gearbox, phase, chart -> last alarm transition, sensor faults)."""
    states = sorted(((*_gearbox_state(phase, alarms, faults), gearbox) for gearbox, phase, alarms, faults in rows),
                    key=lambda r: (r[0], r[1], r[3]))
    counts: dict[str, int] = {}
    for rank, _, _, _ in states:
        label = ("alarm", "sensor fault", "waiting", "learning", "in control")[rank]
        counts[label] = counts.get(label, 0) + 1
    summary = ", ".join(f"{n} {label}" for label, n in counts.items()) or "no gearbox yet"
    lines = [f"### Fleet: {len(states)} gearbox{'es' if len(states) != 1 else ''} ({summary})", "",
             "| gearbox | state | its view |", "| --- | --- | --- |"]
    lines += [f"| {gearbox} | {text} | tab `{gearbox}` |" for _, _, text, gearbox in states]
    return "\n".join(lines) + "\n"


def alarm_text(msg: Alarm) -> str:
    side = "UCL" if msg.direction == "above" else "LCL"
    limit = msg.ucl if msg.direction == "above" else msg.lcl
    limit_text = "none" if limit is None else f"{limit:.6g}"
    verb = "RAISED" if msg.transition == "raised" else "cleared"
    return (
        f"{verb}: {msg.chart} on {msg.feature} {msg.direction} {side} at window {msg.window_index} "
        f"(t = {msg.window_end_s:.3f} s): statistic {msg.statistic:.6g}, {side} {limit_text}, CL {msg.cl:.6g}"
    )


def baseline_markdown(baseline: dict[str, Any]) -> str:
    """The baseline as a person reads it: one row per feature (n, mu0, sigma, how sigma was
    estimated, the normality verdict); anything that is not a diagnostics Baseline as key/value rows."""
    from diagnostics.baseline import Baseline

    try:
        b = Baseline.model_validate(baseline)
    except ValidationError:
        rows = [f"| {k} | {_fmt(v)} |" for k, v in baseline.items() if not isinstance(v, (dict, list))]
        return "\n".join(["### Baseline", "", "| field | value |", "| --- | --- |", *rows]) + "\n"
    lines = [
        "### Baseline (phase I)", "",
        "| feature | n | mu0 (CL) | sigma | estimator | Shapiro-Wilk p | normality |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, f in b.features.items():
        sw = f.normality.shapiro_wilk if f.normality is not None else None
        p_value = _fmt(sw.p_value) if sw is not None else "-"
        verdict = sw.verdict if sw is not None else "-"
        lines.append(f"| {name} | {f.n} | {_fmt(f.mu0)} | {_fmt(f.sigma)} | {f.estimator} | {p_value} | {verdict} |")
    return "\n".join(lines) + "\n"


def _fmt(v) -> str:
    return f"{v:.6g}" if isinstance(v, float) else str(v)


# --------------------------------------------------------------------- sinks


def rerun_executable() -> str:
    """The `rerun` binary shipped inside the rerun-sdk wheel."""
    import rerun_cli

    return str(Path(rerun_cli.__file__).parent / "rerun")


class Sinks:
    """Opens the Rerun sinks of a config on ``recording`` and closes what it started.

    ``serve-web`` runs the SDK's own `rerun` binary with ``--serve-web --bind 127.0.0.1``: in
    rerun-sdk 0.41 the in-process ``serve_web_viewer`` always binds every interface, the binary
    binds both its web server and its gRPC proxy where told.
    """

    def __init__(self, recording, config: ViewConfig):
        self.recording = recording
        self.config = config
        self.web_process = None
        self.description: list[str] = []
        sinks = []
        if config.sink == "spawn":
            self._start_native_viewer()
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{config.grpc_port}/proxy"))
            self.description.append(f"native viewer on 127.0.0.1:{config.grpc_port}")
        elif config.sink == "serve-web":
            self._start_web_server()
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{config.grpc_port}/proxy"))
            self.description.append(
                f"web viewer http://127.0.0.1:{config.web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A"
                f"{config.grpc_port}%2Fproxy"
            )
        elif config.sink == "connect":
            if not config.url or not config.url.startswith(RERUN_SCHEMES):
                raise ValueError(f"--connect: a Rerun URL starts with one of {RERUN_SCHEMES}, got {config.url!r}")
            sinks.append(rr.GrpcSink(config.url))
            self.description.append(f"viewer at {config.url}")
        if config.save is not None:
            sinks.append(rr.FileSink(str(config.save), write_footer=config.footer))
            self.description.append(f"file {config.save}")
        if not sinks:
            raise ValueError("no sink: give one of --spawn, --serve-web, --connect URL, or --save FILE.rrd")
        try:
            recording.set_sinks(*sinks)
        except RuntimeError as exc:  # rerun writes the first messages at once: /dev/full, a full disk
            raise SinkError(f"cannot write to {'; '.join(self.description)}: {exc}") from None

    def _start_native_viewer(self) -> None:
        """A native viewer on 127.0.0.1 (rr.spawn's would listen on every interface); one already
        listening on the port is reused. It is detached: it stays open after the view stops."""
        import subprocess

        if _listening(self.config.grpc_port):
            return
        process = subprocess.Popen(
            [rerun_executable(), "--bind", "127.0.0.1", "--port", str(self.config.grpc_port), "--hide-welcome-screen"],
            # Detached and silent: it outlives the view, and must not hold the view's output open.
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        what = "the native Rerun viewer (is there a display? else --serve-web or --save)"
        _wait_listening(process, self.config.grpc_port, what)
        # It listens before it opens its window, and without a display dies just after.
        try:
            process.wait(timeout=2.0)
        except subprocess.TimeoutExpired:
            return
        raise ValueError(f"{what} exited with code {process.returncode}")

    def _start_web_server(self) -> None:
        import subprocess

        cmd = [
            rerun_executable(), "--serve-web", "--bind", "127.0.0.1",
            "--port", str(self.config.grpc_port), "--web-viewer-port", str(self.config.web_port),
        ]
        self.web_process = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL)
        _wait_listening(self.web_process, self.config.grpc_port,
                        f"rerun --serve-web (ports {self.config.web_port} and {self.config.grpc_port} free?)")

    def close(self) -> None:
        self.recording.flush(timeout_sec=5.0)
        self.recording.disconnect()  # writes the .rrd footer
        if self.web_process is not None and self.web_process.poll() is None:
            self.web_process.terminate()
            try:
                self.web_process.wait(timeout=5.0)
            except Exception:
                self.web_process.kill()


def _listening(port: int) -> bool:
    import socket

    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _wait_listening(process, port: int, what: str, timeout: float = 10.0) -> None:
    """Return once ``process`` accepts connections on 127.0.0.1:``port``: the sink must not
    connect before the viewer listens."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise ValueError(f"{what} exited with code {process.returncode}")
        if _listening(port):
            return
        time.sleep(0.05)
    raise ValueError(f"{what} did not listen on 127.0.0.1:{port} within {timeout:g} s")


def new_recording(recording_id: str | None = None, config: "ViewConfig | None" = None):
    """A recording stream; batched for a file when ``config`` only writes one (file_only)."""
    batcher = file_batcher() if config is not None and config.file_only else None
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id, batcher_config=batcher)
    # Sensor time is the time of everything shown; the wall clock of logging would only add a
    # second, misleading timeline (and is meaningless when converting a recording).
    rec.set_log_time_enabled(False)
    return rec


# --------------------------------------------------------------------- live and offline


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


def _query_state(session, timeout: float):
    def query(gearbox: str) -> MonitorState | None:
        try:
            for reply in session.get(keys.state(gearbox), timeout=timeout):
                if reply.ok is not None:
                    return MonitorState.model_validate_json(reply.ok.payload.to_bytes())
        except Exception:  # no monitor, a bad answer: the view goes on without a baseline
            return None
        return None

    return query


def main(config: ViewConfig, session=None, stop: threading.Event | None = None, recording=None) -> ViewResult:
    """View live traffic until ``stop`` is set (SIGINT/SIGTERM set it from the CLI)."""
    import zenoh

    from services.nodes.session import node_id, open_session

    stop = stop or threading.Event()
    sizes = {"events": config.queue_events, "raw": config.queue_raw}
    inbox = Inbox({lane: sizes[lane] for lane in LANES})
    me = node_id("view")

    def on_sample(sample) -> None:
        # Zenoh's thread: no decoding, no logging, never a wait.
        key = str(sample.key_expr)
        try:
            topic = keys.topic_of(key)
        except ValueError:
            topic = "events"
        inbox.offer(lane_of(topic), (key, sample.payload.to_bytes()))

    # The sinks first: a viewer that cannot start is reported at once, not after Zenoh connects.
    rec = recording if recording is not None else new_recording(config=config)
    sinks = Sinks(rec, config)
    sys.stderr.write(f"gearmon view: {config.gearbox} -> {'; '.join(sinks.description)}\n")
    sys.stderr.flush()

    def publish_status(session, view: RerunView, state: str) -> None:
        """The view's own health per gearbox it shows, so its drops are visible outside Rerun too."""
        counters = {
            "accepted": sum(inbox.accepted.values()),
            "dropped_raw": inbox.dropped["raw"],
            "dropped_events": inbox.dropped["events"],
            "rejected": sum(view.rejected.values()),
        }
        for gearbox in view.layout():
            status = NodeStatus(gearbox=gearbox, node=me, role="view", state=state, counters=counters,
                                wall_time_s=time.time())
            try:
                session.put(keys.status(gearbox), status.model_dump_json(), encoding=zenoh.Encoding.APPLICATION_JSON)
            except zenoh.ZError:  # a router gone away: the view goes on, the file still gets it all
                pass

    def run(session) -> ViewResult:
        view = RerunView(rec, config, query_state=_query_state(session, config.state_timeout), own_node=me)
        selector = f"{keys.ROOT}/{config.gearbox}/**"
        subscriber = session.declare_subscriber(selector, on_sample)
        # Alive only once subscribed: whoever waits for the token misses nothing after it.
        token = session.liveliness().declare_token(keys.node_token("view", me))
        deadline = None if config.max_seconds is None else time.monotonic() + config.max_seconds
        next_counts = next_status = time.monotonic()
        try:
            while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                item = inbox.take(timeout=0.1)
                if item is not None:
                    view.handle(*item)
                now = time.monotonic()
                if now >= next_counts:
                    view.log_counts(dict(inbox.dropped))
                    next_counts = now + config.drops_period
                if now >= next_status:
                    publish_status(session, view, "running")
                    next_status = now + config.status_period
        finally:
            subscriber.undeclare()
            token.undeclare()
            while (item := inbox.take(timeout=0)) is not None:
                view.handle(*item)
            view.finish()
            view.log_counts(dict(inbox.dropped))
            publish_status(session, view, "stopped")
        return ViewResult(
            dict(view.logged), dict(view.rejected), dict(inbox.accepted), dict(inbox.dropped),
            sorted(view.layout()), sinks.description, dict(view.last_rejection),
        )

    try:
        if session is not None:
            return run(session)
        with open_session(config.zenoh()) as own:
            return run(own)
    finally:
        sinks.close()


def view_recording(path: str | Path, config: ViewConfig, recording=None) -> ViewResult:
    """Log a recorded MCAP file through the same RerunView (no queue: nothing to keep up with)."""
    from services.record import MONITOR_METADATA_PREFIX
    from services.recording import RecordingReader

    rec = recording if recording is not None else new_recording(config=config)
    sinks = Sinks(rec, config)
    view = RerunView(rec, config)
    pattern = config.gearbox
    reader = RecordingReader(str(path))
    try:
        for message in reader.messages():
            try:
                gearbox = keys.gearbox_of(message.topic)
            except ValueError:
                continue
            if _matches(pattern, gearbox):
                view.handle(message.topic, message.data)
        # The recorder stores each monitor's state (with its baseline) in metadata records.
        for name, record in reader.metadata.items():
            if name.startswith(MONITOR_METADATA_PREFIX) and "monitor_state" in record:
                try:
                    state = MonitorState.model_validate_json(record["monitor_state"])
                except ValidationError:
                    view._reject("state")
                    continue
                if _matches(pattern, state.gearbox):
                    view.log_state(state.gearbox, state)
        view.finish()
        view.log_counts({})
    finally:
        sinks.close()
    if reader.truncated:
        sys.stderr.write(f"gearmon view: {path} is truncated ({reader.stop_reason}); showed what was readable\n")
    return ViewResult(dict(view.logged), dict(view.rejected), {}, {}, sorted(view.layout()), sinks.description,
                      dict(view.last_rejection))


def _matches(pattern: str, gearbox: str) -> bool:
    """Does a gearbox id match a normalised gearbox pattern (``*`` or a chunk with ``$*``)?"""
    import fnmatch

    return pattern == "*" or fnmatch.fnmatchcase(gearbox, pattern.replace("$*", "*"))


# --------------------------------------------------------------------- CLI


def configure(parser: argparse.ArgumentParser) -> None:
    from schemas.geometry import add_geometry_arguments
    from services.config import STREAM_RATE_HELP, add_config_argument, default_help
    from services.nodes.session import add_session_arguments

    parser.add_argument(
        "mcap", nargs="?", type=Path, default=None, metavar="FILE.mcap",
        help="view a recorded MCAP file instead of live Zenoh traffic",
    )
    parser.add_argument("--gearbox", default=None, metavar="PATTERN",
                        help=default_help(ViewConfig, "gearbox", "gearbox id or pattern to show (gb-*, *)"))
    sink = parser.add_mutually_exclusive_group()
    sink.add_argument("--spawn", action="store_true", help="start a native Rerun viewer and stream to it (the default)")
    sink.add_argument("--serve-web", action="store_true",
                      help="serve the web viewer and its gRPC proxy, bound to 127.0.0.1 only")
    sink.add_argument("--headless", action="store_true", help="no viewer at all (use with --save)")
    parser.add_argument("--save", type=Path, default=None, metavar="FILE.rrd",
                        help="also write everything to a Rerun .rrd file (alone: headless)")
    parser.add_argument("--no-footer", dest="footer", action="store_false", default=None,
                        help="no chunk manifest at the end of the .rrd: for runs of many hours, whose manifest "
                        "would grow in memory (`rerun rrd optimize` adds it afterwards)")
    parser.add_argument("--web-port", type=int, default=None,
                        help=default_help(ViewConfig, "web_port", "HTTP port of --serve-web"))
    parser.add_argument("--grpc-port", type=int, default=None,
                        help=default_help(ViewConfig, "grpc_port", "gRPC port of the viewer (--spawn, --serve-web)"))
    parser.add_argument("--envelope", type=int, default=None, metavar="N",
                        help=default_help(ViewConfig, "envelope", "samples per min/max point of the raw trace"))
    parser.add_argument("--spectrum-window", type=int, default=None, metavar="N",
                        help=default_help(ViewConfig, "spectrum_window", "samples in each spectrum"))
    add_geometry_arguments(parser, sample_rate=True, sample_rate_help=STREAM_RATE_HELP)
    parser.add_argument("--spectrum-period", type=float, default=None, metavar="S",
                        help=default_help(ViewConfig, "spectrum_period", "sensor seconds between spectra"))
    parser.add_argument("--queue-raw", type=int, default=None, metavar="N",
                        help=default_help(ViewConfig, "queue_raw", "acceleration and tach messages queued before the viewer drops"))
    parser.add_argument("--queue-events", type=int, default=None, metavar="N",
                        help=default_help(ViewConfig, "queue_events", "other messages queued before the viewer drops"))
    parser.add_argument("--duration", dest="max_seconds", type=float, default=None, metavar="S",
                        help="stop by itself after S wall seconds (default: until Ctrl-C)")
    add_config_argument(parser)
    add_session_arguments(parser)
    parser.epilog = (
        "--connect takes both kinds of endpoint: a Rerun URL (rerun+http://HOST:PORT/proxy) streams to\n"
        "that viewer; anything else (tcp/HOST:PORT) is a Zenoh router, as for every node."
    )


def config_from_args(args: argparse.Namespace) -> ViewConfig:
    from services.errors import UsageError
    from services.config import load

    rerun_urls = [c for c in (args.connect or []) if "://" in c]
    zenoh_endpoints = [c for c in (args.connect or []) if "://" not in c]
    for url in rerun_urls:
        if not url.startswith(RERUN_SCHEMES):
            raise UsageError(f"--connect {url}: a Rerun URL starts with one of {', '.join(RERUN_SCHEMES)}")
    if len(rerun_urls) > 1:
        raise UsageError("--connect: give at most one Rerun URL")
    chosen = [name for name, on in (("--spawn", args.spawn), ("--serve-web", args.serve_web),
                                    ("--headless", args.headless), ("--connect URL", bool(rerun_urls))) if on]
    if len(chosen) > 1:
        raise UsageError(f"choose one viewer sink, got {' and '.join(chosen)}")
    if args.serve_web:
        sink = "serve-web"
    elif rerun_urls:
        sink = "connect"
    elif args.headless or (args.save is not None and not args.spawn):
        sink = "none"
    else:
        sink = "spawn"
    if sink == "none" and args.save is None:
        raise UsageError("--headless needs --save FILE.rrd (otherwise nothing is shown or kept)")
    if args.mcap is not None and args.max_seconds is not None:
        raise UsageError("--duration applies to live viewing, not to an MCAP file")
    ns = argparse.Namespace(**{**vars(args), "connect": zenoh_endpoints or None, "sink": sink, "url": (rerun_urls or [None])[0]})
    return load(ViewConfig, ns, "view")


class SinkError(Exception):
    """A viewer sink that cannot be written (exit code 1, like any output that cannot be written)."""


def run(args: argparse.Namespace) -> int:
    from services.errors import UsageError

    config = config_from_args(args)
    if args.mcap is not None and not args.mcap.is_file():
        raise UsageError(f"FILE.mcap {args.mcap}: no such file")
    if config.save is not None and not config.save.parent.exists():
        raise UsageError(f"--save {config.save}: directory {config.save.parent} does not exist")
    from services.nodes.session import stop_event_on_signals

    stop = stop_event_on_signals()
    try:
        if args.mcap is not None:
            from services.recording import RecordingError

            try:
                result = view_recording(args.mcap, config)
            except RecordingError as exc:
                raise UsageError(str(exc)) from None
        else:
            result = main(config, stop=stop)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    except SinkError as exc:
        sys.stderr.write(f"gearmon view: error: {exc}\n")
        return 1
    counts = ", ".join(f"{k} {v}" for k, v in sorted(result.logged.items())) or "nothing"
    for topic, reason in sorted(result.last_rejection.items()):
        sys.stderr.write(f"gearmon view: rejected {result.rejected[topic]} {topic} payload(s), the last: {reason}\n")
    dropped = sum(result.dropped.values())
    rejected = sum(result.rejected.values())
    sys.stderr.write(
        f"gearmon view: logged {counts}; dropped {dropped}, rejected {rejected}; "
        f"gearboxes {', '.join(result.gearboxes) or 'none'} -> {'; '.join(result.sinks)}\n"
    )
    return 0


# --------------------------------------------------------------------- reading back


def recorded_rows(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """What an .rrd file holds, read with Rerun's own reader: entity path -> rows in time order.

    Each row maps a timeline to its value (``sensor_time`` in float seconds, ``window`` as int;
    absent on static rows) and each component (``Scalars:scalars``, ``TextLog:text``, ...) to its
    first value (tensors such as ``BarChart:values`` as a float array). For tests, checks and
    summaries; the viewer itself never reads files back.
    """
    import pyarrow as pa
    from rerun.chunk import RrdReader

    rows: dict[str, list[dict[str, Any]]] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        columns = {}
        for name in batch.schema.names:
            if name.startswith("rerun.controls"):
                continue
            col = batch.column(name)
            if pa.types.is_duration(col.type):
                columns[name] = [None if v is None else v / 1e9 for v in col.cast(pa.int64()).to_pylist()]
            else:
                columns[name] = [_first(v) for v in col.to_pylist()]
        out = rows.setdefault(chunk.entity_path, [])
        for i in range(chunk.num_rows):
            out.append({name: values[i] for name, values in columns.items()})
    for entity_rows in rows.values():
        entity_rows.sort(key=lambda r: (r.get(SENSOR_TIME) is not None, r.get(SENSOR_TIME) or 0.0))
    return rows


def _first(value):
    """A component batch's first element; tensors become float arrays."""
    if isinstance(value, list):
        if not value:
            return None
        value = value[0]
    if isinstance(value, dict) and "buffer" in value and "shape" in value:
        return np.asarray(value["buffer"], dtype=np.float64)
    return value
