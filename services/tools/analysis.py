"""Offline analysis: a recording's or a measurement file's payloads through the monitor's stream.

The samples go, in order, through the same per-gearbox stream the monitor node uses
(services.monitoring.stream.GearboxStream around diagnostics.monitor.ConditionMonitor), in the same
binary chunks `gearmon ingest` publishes: the same windows, features, charts and alarms as live, to
the window, with no Zenoh in between. :func:`analyze` reads a gearmon MCAP recording,
:func:`analyze_file` a measurement file (services.measurements); `gearmon analyze`
(services/tools/analyze.py) and `gearmon baseline` are their command lines.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from schemas import keys
from schemas.recording import MONITOR_METADATA_PREFIX, kind_of
from services.monitoring.stream import GearboxStream
from services.recording.errors import RecordingError
from services.recording.reader import RecordingReader


class GeometryMismatch(RecordingError):
    """A recorded stream that the configured geometry (or the baseline's) does not fit, e.g. its
    sample rate: analysing it would chart windows of another geometry than the baseline's."""


@dataclass
class GearboxAnalysis:
    gearbox: str
    alarms: list = field(default_factory=list)  # schemas.messages.Alarm, in order
    windows: int = 0
    samples: int = 0
    sample_rate: float | None = None
    baseline_window: int | None = None
    counters: dict[str, int] = field(default_factory=dict)
    baseline: object = None  # the diagnostics.baseline.Baseline monitored with (given or learned)
    channel: str | None = None  # the file's channel (a measurement file), for the baseline's name
    missing: dict[str, str] = field(default_factory=dict)  # features left without a baseline, and why
    tach: str | None = None  # what the derived tach found, when the revolutions came from the signal


@dataclass
class Analysis:
    gearboxes: dict[str, GearboxAnalysis]
    seconds: float  # wall time of the analysis
    truncated: bool
    stop_reason: str | None
    # Messages on accel/tach keys whose gearbox id is not valid (schemas.keys): skipped, counted.
    invalid_ids: int = 0

    def sensor_seconds(self) -> float:
        return sum(g.samples / g.sample_rate for g in self.gearboxes.values() if g.sample_rate)


def recorded_monitor_state(reader: RecordingReader, gearbox: str) -> dict | None:
    """The ConditionMonitor state the recorder stored for ``gearbox`` (the last one), or None."""
    record = reader.metadata.get(MONITOR_METADATA_PREFIX + gearbox)
    if record is None or "monitor_state" not in record:
        return None
    return json.loads(record["monitor_state"]).get("monitor")


class Analyzer:
    """The streams of every gearbox of one analysis, fed the payloads the monitor node would get.

    ``monitor_for(gearbox)`` makes each gearbox's ConditionMonitor; ``accel`` and ``tach`` take a
    payload each (the binary chunk, the Tach JSON), as the monitor node's loop does.
    """

    def __init__(self, monitor_for, on_alarm=None, config_for_rate=None, on_feature=None):
        self.monitor_for = monitor_for
        self.on_alarm = on_alarm
        self.on_feature = on_feature  # (gearbox, FeatureSample) for every window, when given
        # gearbox -> (sample rate -> MonitorConfig) or None, as GearboxStream takes it.
        self.config_for_rate = config_for_rate or (lambda gearbox: None)
        self.streams: dict[str, GearboxStream] = {}
        self.results: dict[str, GearboxAnalysis] = {}
        self.started = time.perf_counter()

    def stream(self, gearbox: str) -> GearboxStream:
        stream = self.streams.get(gearbox)
        if stream is None:
            stream = self.streams[gearbox] = GearboxStream(
                gearbox, self.monitor_for(gearbox), node="analyze", config_for_rate=self.config_for_rate(gearbox))
            self.results[gearbox] = GearboxAnalysis(gearbox)
        return stream

    def tach(self, gearbox: str, payload: bytes) -> None:
        stream = self.streams.get(gearbox) or self.stream(gearbox)
        # Tach pulses change nothing for time-domain features: skipping them is only faster.
        if stream.monitor.config.synchronous:
            stream.accept_tach(payload)

    def accel(self, gearbox: str, payload: bytes) -> None:
        stream = self.streams.get(gearbox) or self.stream(gearbox)
        stream.accept_accel(payload)
        if stream.geometry_refused is not None:
            raise GeometryMismatch(f"gearbox {gearbox}: {stream.geometry_refused}")
        if stream.due():
            self.drain(gearbox)

    def drain(self, gearbox: str, final: bool = False) -> None:
        result = self.results[gearbox]
        for topic, _, message in self.streams[gearbox].flush(final):
            if topic == "alarm":
                result.alarms.append(message)
                if self.on_alarm is not None:
                    self.on_alarm(message)
            elif topic == "baseline":
                if message.baseline is not None:
                    result.baseline_window = message.window_index
                result.missing = dict(message.missing)
            elif topic == "feature" and self.on_feature is not None:
                self.on_feature(gearbox, message())

    def finish(self, truncated: bool = False, stop_reason: str | None = None) -> Analysis:
        for gearbox in self.streams:
            self.drain(gearbox, final=True)  # the end of the input: as a source that stops
        seconds = time.perf_counter() - self.started
        for gearbox, stream in self.streams.items():
            result = self.results[gearbox]
            result.counters = stream.counters
            result.windows = stream.counters["windows"]
            result.samples = stream.counters["samples"]
            result.sample_rate = stream.sample_rate
            tracker = stream.monitor.tracker
            result.tach = None if tracker is None else tracker.describe()
            result.baseline = stream.monitor.baseline
        return Analysis(self.results, seconds, truncated, stop_reason)


def analyze(
    path: str | Path,
    monitor_config=None,
    baseline=None,
    from_recording: bool = False,
    gearbox_pattern: str = "*",
    on_alarm=None,
    config_for_rate=None,
) -> Analysis:
    """Analyse every gearbox of the recording whose id matches ``gearbox_pattern``.

    ``monitor_config``: a diagnostics.monitor.MonitorConfig (default: the monitor node's default);
    ``baseline``: a diagnostics.baseline.Baseline to monitor with from the start, or a callable
    gearbox -> Baseline | None; ``from_recording``: take both from the recording's metadata;
    ``on_alarm(alarm)`` is called as each alarm is found; ``config_for_rate(sample_rate)``: the
    MonitorConfig for a stream of that rate (the geometry settings resolved at the recording's own
    rate); None: ``monitor_config``'s rate only.
    """
    from diagnostics.monitor import ConditionMonitor, MonitorConfig

    pattern = keys.check_gearbox_pattern(gearbox_pattern)
    config = monitor_config if monitor_config is not None else MonitorConfig()
    baseline_of = baseline if callable(baseline) else (lambda gearbox: baseline)
    if config_for_rate is None:  # the given configuration at the recording's own rate, windows unchanged
        def config_for_rate(rate: float) -> MonitorConfig:
            return MonitorConfig.model_validate({**config.model_dump(), "sample_rate": rate})
    if from_recording:
        # The metadata of a finished recording is read in a first, cheap pass over its records.
        first = RecordingReader(path)
        for _ in first.messages():
            pass
    reader = RecordingReader(path)

    def monitor_for(gearbox: str):
        state = recorded_monitor_state(first, gearbox) if from_recording else None
        if from_recording and state is None:
            raise RecordingError(f"the recording holds no monitor state for gearbox {gearbox!r}")
        if state is not None:
            recorded = ConditionMonitor.from_state(state)
            return ConditionMonitor(recorded.config, baseline=recorded.baseline)
        return ConditionMonitor(config, baseline=baseline_of(gearbox))

    # A monitor restored from the recording keeps its recorded configuration, rate included.
    analyzer = Analyzer(monitor_for, on_alarm, lambda gearbox: None if from_recording else config_for_rate)
    # What each topic is, decided once per topic: (kind, gearbox) to analyse, or None to skip.
    routes: dict[str, tuple[str, str] | None] = {}
    invalid: set[str] = set()  # topics whose gearbox id is not valid
    invalid_ids = 0

    def route(topic: str) -> tuple[str, str] | None:
        kind = kind_of(topic)
        if kind not in ("accel", "tach"):
            return None
        gearbox = keys.gearbox_of(topic)
        if not keys.is_gearbox_id(gearbox):
            invalid.add(topic)
            return None
        if not keys.gearbox_matches(pattern, gearbox):
            return None
        return kind, gearbox

    for message in reader.messages():
        topic = message.topic
        where = routes[topic] if topic in routes else routes.setdefault(topic, route(topic))
        if where is None:
            invalid_ids += topic in invalid
            continue
        kind, gearbox = where
        if kind == "tach":
            analyzer.tach(gearbox, message.data)
        else:
            analyzer.accel(gearbox, message.data)
    analysis = analyzer.finish(reader.truncated, reader.stop_reason)
    analysis.invalid_ids = invalid_ids
    return analysis


def analyze_file(source, monitor_config=None, baseline=None, on_alarm=None, on_feature=None, progress=None) -> Analysis:
    """Analyse each channel of a measurement file (a services.settings.FileSource, or
    an OpenedSource) as its own gearbox stream.

    ``monitor_config``: a MonitorConfig (set to the file's rate), or a callable gearbox ->
    MonitorConfig; ``baseline``: a Baseline for every stream, a callable (gearbox, channel name) -> Baseline | None,
    or None to learn it in phase I. The samples go through the binary chunk codec on the way in,
    exactly as `gearmon ingest` publishes them (float32), so the alarms equal those of ingest ->
    monitor. ``on_feature(gearbox, FeatureSample)``: called with every window's features;
    ``progress(fraction)``: how much of the file has been read, after each block (where known).
    Raises MeasurementError for a file that cannot be read as asked.
    """
    from diagnostics.monitor import ConditionMonitor, MonitorConfig
    from schemas import accel_chunk
    from schemas.messages import Tach
    from services.measurements.source import OpenedSource, open_source

    opened = source if isinstance(source, OpenedSource) else open_source(source)
    rate, units = opened.sample_rate, opened.units
    if callable(monitor_config):
        config_of = monitor_config
    else:
        config = monitor_config if monitor_config is not None else MonitorConfig()
        if config.sample_rate != rate:  # the given configuration at the file's rate, windows unchanged
            config = MonitorConfig.model_validate({**config.model_dump(), "sample_rate": rate})
        config_of = lambda gearbox: config  # noqa: E731
    baseline_of = baseline if callable(baseline) else (lambda gearbox, channel: baseline)
    channels = {g: ch.name for g, ch in opened.gearboxes.items()}
    analyzer = Analyzer(lambda g: ConditionMonitor(config_of(g), baseline=baseline_of(g, channels[g])), on_alarm,
                        on_feature=on_feature)
    with opened:
        for gearbox in opened.gearboxes:
            analyzer.stream(gearbox)
            analyzer.results[gearbox].channel = channels[gearbox]
        for gearbox, first, samples, pulses in opened.blocks():
            if pulses is not None:
                analyzer.tach(gearbox, Tach(
                    gearbox=gearbox, sample_rate=rate, block_start_index=first, block_end_index=first + len(samples),
                    pulse_indices=pulses.tolist()).model_dump_json().encode())
            analyzer.accel(gearbox, accel_chunk.encode(first, rate, first / rate, samples, units))
            analyzer.drain(gearbox)
            if progress is not None and (done := opened.measurement.progress()) is not None:
                progress(done)
    return analyzer.finish()
