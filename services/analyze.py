"""Run the diagnostics offline on a recorded MCAP file, as fast as the machine allows.

Reads the acceleration (and tach) channels of the recording and feeds them, in recorded order,
through the same per-gearbox stream the monitor node uses (services.monitor.GearboxStream around
diagnostics.monitor.ConditionMonitor): the same windows, features, charts and alarms as live, with
no Zenoh in between. Prints each alarm transition and a summary per gearbox; --json prints the
alarms as JSON lines in the alarm schema (schemas/json/alarm.schema.json) and the summary on stderr.

Which baseline: --baseline FILE (as `gearmon monitor --baseline FILE`); --from-recording takes the
monitor configuration and baseline stored in the recording's metadata by the recorder (the state
the live monitor reported); otherwise phase I learns it from the first --learn windows of the
recording, as a monitor started with the stream would.

examples:
  gearmon analyze run.mcap
  gearmon analyze run.mcap --baseline state/gb1.baseline.json --json > alarms.jsonl
  gearmon analyze run.mcap --from-recording
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from pydantic import ValidationError

from schemas import keys
from schemas.geometry import add_geometry_arguments, add_tach_arguments, geometry_settings
from services.record import MONITOR_METADATA_PREFIX
from services.recording import RecordingError, RecordingReader, kind_of

# Chunks accepted between two pushes into the ConditionMonitor: contiguous chunks are merged into
# one push (the windows are the same whatever the chunking). 32 and 64 measured alike, 256 slower:
# merging costs time quadratic in the batch, pushing costs per push.
BATCH_CHUNKS = 64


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
    ``baseline``: a diagnostics.baseline.Baseline to monitor with from the start; ``from_recording``:
    take both from the recording's metadata; ``on_alarm(alarm)`` is called as each alarm is found;
    ``config_for_rate(sample_rate)``: the MonitorConfig for a stream of that rate (the geometry
    settings resolved at the recording's own rate); None: ``monitor_config``'s rate only.
    """
    import zenoh

    from diagnostics.monitor import ConditionMonitor, MonitorConfig
    from services.monitor import GearboxStream

    wanted = zenoh.KeyExpr(keys.accel(keys.gearbox_pattern(gearbox_pattern)))
    config = monitor_config if monitor_config is not None else MonitorConfig()
    if config_for_rate is None:  # the given configuration at the recording's own rate, windows unchanged
        def config_for_rate(rate: float) -> MonitorConfig:
            return MonitorConfig.model_validate({**config.model_dump(), "sample_rate": rate})
    if from_recording:
        # The metadata of a finished recording is read in a first, cheap pass over its records.
        first = RecordingReader(path)
        for _ in first.messages():
            pass
    reader = RecordingReader(path)
    streams: dict[str, GearboxStream] = {}
    results: dict[str, GearboxAnalysis] = {}
    pending: dict[str, int] = {}
    started = time.perf_counter()
    invalid_ids = 0

    def stream_for(gearbox: str) -> GearboxStream:
        stream = streams.get(gearbox)
        if stream is None:
            state = recorded_monitor_state(first, gearbox) if from_recording else None
            if from_recording and state is None:
                raise RecordingError(f"the recording holds no monitor state for gearbox {gearbox!r}")
            if state is not None:
                recorded = ConditionMonitor.from_state(state)
                monitor = ConditionMonitor(recorded.config, baseline=recorded.baseline)
            else:
                monitor = ConditionMonitor(config, baseline=baseline)
            stream = streams[gearbox] = GearboxStream(
                gearbox, monitor, node="analyze", config_for_rate=None if state is not None else config_for_rate
            )
            results[gearbox] = GearboxAnalysis(gearbox)
            pending[gearbox] = 0
        return stream

    def drain(gearbox: str) -> None:
        result = results[gearbox]
        for topic, _, message in streams[gearbox].flush():
            if topic == "alarm":
                result.alarms.append(message)
                if on_alarm is not None:
                    on_alarm(message)
            elif topic == "baseline" and message.baseline is not None:
                result.baseline_window = message.window_index
        pending[gearbox] = 0

    # What each topic is, decided once per topic: (kind, gearbox) to analyse, or None to skip.
    routes: dict[str, tuple[str, str] | None] = {}
    invalid: set[str] = set()  # topics whose gearbox id is not valid

    def route(topic: str) -> tuple[str, str] | None:
        kind = kind_of(topic)
        if kind not in ("accel", "tach"):
            return None
        gearbox = keys.gearbox_of(topic)
        if not keys.is_gearbox_id(gearbox):
            invalid.add(topic)
            return None
        if not wanted.includes(zenoh.KeyExpr(keys.accel(gearbox))):
            return None
        return kind, gearbox

    for message in reader.messages():
        topic = message.topic
        where = routes[topic] if topic in routes else routes.setdefault(topic, route(topic))
        if where is None:
            invalid_ids += topic in invalid
            continue
        kind, gearbox = where
        stream = streams.get(gearbox) or stream_for(gearbox)
        if kind == "tach":
            # Tach pulses change nothing for time-domain features: skipping them is only faster.
            if stream.monitor.config.synchronous:
                stream.accept_tach(message.data)
            continue
        stream.accept_accel(message.data)
        if stream.geometry_refused is not None:
            raise GeometryMismatch(f"gearbox {gearbox}: {stream.geometry_refused}")
        pending[gearbox] += 1
        if pending[gearbox] >= BATCH_CHUNKS:
            drain(gearbox)
    for gearbox in streams:
        drain(gearbox)
    seconds = time.perf_counter() - started
    for gearbox, stream in streams.items():
        result = results[gearbox]
        result.counters = dict(stream.counters)
        result.windows = stream.counters["windows"]
        result.samples = stream.counters["samples"]
        result.sample_rate = stream.sample_rate
    return Analysis(results, seconds, reader.truncated, reader.stop_reason, invalid_ids)


def alarm_line(alarm) -> str:
    return (
        f"{alarm.gearbox}  window {alarm.window_index:>5}  {alarm.window_start_s:9.3f}-{alarm.window_end_s:.3f} s  "
        f"{alarm.chart}/{alarm.feature}  {alarm.transition} ({alarm.direction})  "
        f"statistic {alarm.statistic:.6g}  limits [{_fmt(alarm.lcl)}, {alarm.ucl:.6g}]"
    )


def _fmt(value) -> str:
    return "-" if value is None else f"{value:.6g}"


def summary_lines(analysis: Analysis) -> list[str]:
    lines = []
    sensor = analysis.sensor_seconds()
    for g in analysis.gearboxes.values():
        raised = [a for a in g.alarms if a.transition == "raised"]
        first = f", first at window {raised[0].window_index} ({raised[0].window_end_s:.3f} s)" if raised else ""
        lines.append(
            f"{g.gearbox}: {g.samples} samples ({g.samples / g.sample_rate if g.sample_rate else 0:.3f} s), "
            f"{g.windows} windows, {len(raised)} alarms raised{first}, "
            f"{len(g.alarms) - len(raised)} cleared; gaps {g.counters.get('gaps', 0)}, "
            f"rejected {g.counters.get('rejected', 0)}"
            + (f"; baseline learned at window {g.baseline_window}" if g.baseline_window is not None else "")
        )
    rate = sensor / analysis.seconds if analysis.seconds > 0 else float("inf")
    lines.append(f"analysed {sensor:.3f} s of signal in {analysis.seconds:.3f} s ({rate:.0f}x real time)")
    if analysis.truncated:
        lines.append(f"the recording is truncated ({analysis.stop_reason}); analysed what is readable")
    if analysis.invalid_ids:
        lines.append(f"skipped {analysis.invalid_ids} messages on keys whose gearbox id is not valid")
    if not analysis.gearboxes:
        lines.append("no acceleration channel in the recording")
    return lines


def configure(parser) -> None:
    from services.config import STREAM_RATE_HELP, MonitorNodeConfig, default_help, features_help

    parser.add_argument("file", type=Path, metavar="FILE.mcap", help="the recording to analyse")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--baseline", type=Path, default=None, metavar="FILE",
                        help="a saved baseline (JSON, schemas/json/baseline.schema.json): skip phase I")
    source.add_argument("--from-recording", action="store_true",
                        help="use the monitor configuration and baseline stored in the recording")
    parser.add_argument("--learn", type=int, default=None, metavar="N",
                        help="phase I windows when no baseline is given (default 30)")
    parser.add_argument("--features", nargs="+", default=None, metavar="NAME", help=features_help())
    parser.add_argument("--charts", nargs="+", default=None, metavar="KIND",
                        help=default_help(MonitorNodeConfig, "charts", "chart kinds"))
    parser.add_argument("--detector", type=Path, default=None, metavar="FILE.json",
                        help="a detector preset (as gearmon monitor --detector); --features/--charts/--learn and the "
                        "geometry flags override it")
    add_geometry_arguments(parser, sample_rate=True, sample_rate_help=STREAM_RATE_HELP)
    add_tach_arguments(parser)
    parser.add_argument("--gearbox", default="*", metavar="PATTERN", help="gearboxes to analyse (default: all)")
    parser.add_argument("--json", action="store_true", help="print alarms as JSON lines (alarm schema); summary on stderr")


def run(args) -> int:
    from services.cli import UsageError
    from diagnostics.errors import GeometryError
    from services.config import MonitorNodeConfig

    geometry = geometry_settings(args)
    if args.from_recording and (geometry or any(v is not None for v in (args.learn, args.features, args.charts, args.detector))):
        raise UsageError("--from-recording takes the monitor settings from the recording: drop "
                         "--learn/--features/--charts/--detector and the geometry flags")
    baseline = None
    if args.baseline is not None:
        from services.config import read_baseline

        try:
            baseline = read_baseline(args.baseline)
        except ValueError as exc:
            raise UsageError(f"--baseline: {exc}") from None
    # A baseline brings the geometry it was learned with; flags that contradict it are refused.
    base = None if baseline is None else baseline.geometry
    try:
        node = MonitorNodeConfig(
            **{k: getattr(args, k) for k in ("learn", "features", "charts", "detector") if getattr(args, k) is not None},
            **geometry,
        )
        monitor_config = node.monitor_config(base=base)
        keys.gearbox_pattern(args.gearbox)
        if baseline is not None:
            baseline.check_geometry(monitor_config.geometry)
    except (ValidationError, ValueError) as exc:
        where = f"--baseline {args.baseline}: " if isinstance(exc, GeometryError) else ""
        raise UsageError(where + (str(exc).splitlines()[0] if not isinstance(exc, ValidationError) else
                         "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()))) from None

    out = sys.stdout
    on_alarm = (lambda a: out.write(a.model_dump_json() + "\n")) if args.json else (lambda a: out.write(alarm_line(a) + "\n"))
    try:
        analysis = analyze(args.file, monitor_config, baseline, args.from_recording, args.gearbox, on_alarm,
                           config_for_rate=lambda rate: node.monitor_config(sample_rate=rate, base=base))
    except GeometryMismatch as exc:
        raise UsageError(f"{args.file}: {exc}") from None
    except RecordingError as exc:
        sys.stderr.write(f"gearmon analyze: error: {exc}\n")
        return 2
    summary = sys.stderr if args.json else sys.stdout
    summary.write("\n".join(summary_lines(analysis)) + "\n")
    if analysis.truncated:  # what is readable was analysed, and the exit code says the file is damaged
        sys.stderr.write(f"gearmon analyze: error: {args.file} is truncated ({analysis.stop_reason}); "
                         f"analysed what is readable\n")
        return 2
    return 0
