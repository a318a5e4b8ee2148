"""Run the diagnostics offline on a recording or a measurement file, as fast as the machine allows.

FILE is a gearmon MCAP recording or a measurement file: CSV (.csv, .csv.gz, .txt, .tsv), WAV, NumPy
(.npy, .npz) or MATLAB (.mat, v5 to v7.3) -- docs/measurements.md. Its samples go, in order,
through the same per-gearbox stream the monitor node uses (services.tools.analysis), in the same
binary chunks `gearmon ingest` publishes: the same windows, features, charts and alarms as live, to
the window, with no Zenoh in between. Prints
each alarm transition and a summary per gearbox; --json prints the alarms as JSON lines in the
alarm schema (schemas/json/alarm.schema.json) and the summary on stderr.

A measurement file: each --channel is its own stream, the gearbox --gearbox ID (default: the file's
stem) for one channel, <ID>.<channel> for several. A recording: each recorded gearbox, --gearbox
a pattern of them.

Which baseline: --baseline PATH (a baseline file for every stream, or a folder holding
<channel>.baseline.json per channel -- <gearbox>.baseline.json for a recording); --from-recording
takes the monitor configuration and baseline stored in the recording's metadata by the recorder;
otherwise phase I learns it from the first --learn windows, as a monitor started with the stream
would. --save-baseline PATH writes what phase I learned (one stream: the file PATH; several: the
folder PATH, one <channel>.baseline.json each), usable by `gearmon monitor --baseline` and by
another analyze; it is written only when the whole file was read without error. Several healthy
files make one baseline with `gearmon baseline`.

examples:
  gearmon analyze run.mcap
  gearmon analyze run.mcap --baseline state/gb1.baseline.json --json > alarms.jsonl
  gearmon analyze run.mcap --from-recording
  gearmon analyze healthy.csv --sample-rate 20000 --channel acc_x --end 30 --learn 100 --save-baseline acc_x.json
  gearmon analyze damaged.csv --sample-rate 20000 --channel acc_x --baseline acc_x.json
  gearmon analyze rig.wav --start 60 --baseline acc_x.json --json
"""

from __future__ import annotations

import sys
from pathlib import Path

from pydantic import ValidationError

from schemas import keys
from schemas.geometry import add_geometry_arguments, add_tach_arguments, geometry_settings
from services.recording.errors import RecordingError
from services.tools.analysis import Analysis, GeometryMismatch, analyze, analyze_file


class ReadingBar:
    """A progress bar of the file being read (stderr, only on a terminal): ``update(fraction)``."""

    def __init__(self, path: Path):
        from tqdm import tqdm

        self._bar = tqdm(total=1000, desc=path.name, file=sys.stderr, disable=not sys.stderr.isatty(),
                         bar_format="{desc}: {percentage:3.0f}%|{bar}| {elapsed}<{remaining}", leave=False)

    def update(self, fraction: float) -> None:
        self._bar.update(round(fraction * 1000) - self._bar.n)

    def around(self, write):
        """``write`` (a line to stdout) with the bar lifted off the terminal meanwhile."""
        if self._bar.disable:
            return write

        def lifted(*args):
            with self._bar.external_write_mode(file=sys.stdout):
                write(*args)

        return lifted

    def close(self) -> None:
        self._bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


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
        if g.tach is not None:
            lines.append(f"{g.gearbox}: {g.tach}")
        if g.missing:
            lines.append(f"{g.gearbox}: not charted: " + "; ".join(f"{n} ({why})" for n, why in g.missing.items()))
    rate = sensor / analysis.seconds if analysis.seconds > 0 else float("inf")
    streams = f" ({len(analysis.gearboxes)} streams together)" if len(analysis.gearboxes) > 1 else ""
    lines.append(f"analysed {sensor:.3f} s of signal{streams} in {analysis.seconds:.3f} s ({rate:.0f}x real time)")
    if analysis.truncated:
        lines.append(f"the recording is truncated ({analysis.stop_reason}); analysed what is readable")
    if analysis.invalid_ids:
        lines.append(f"skipped {analysis.invalid_ids} messages on keys whose gearbox id is not valid")
    if not analysis.gearboxes:
        lines.append("no acceleration channel in the recording")
    return lines


def configure(parser) -> None:
    from services.settings import MonitorNodeConfig, default_help, features_help
    from services.settings.source import add_file_arguments

    add_file_arguments(parser, sample_rate=False)
    parser.add_argument("--gearbox", default=None, metavar="ID|PATTERN",
                        help="a measurement file: the gearbox id (default: the file's stem; <ID>.<channel> for several "
                        "channels); a recording: the gearboxes to analyse (default: all)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--baseline", type=Path, default=None, metavar="PATH",
                        help="a saved baseline (JSON, schemas/json/baseline.schema.json) for every stream, or a folder "
                        "with <channel>.baseline.json (<gearbox>.baseline.json for a recording): skip phase I")
    source.add_argument("--from-recording", action="store_true",
                        help="a recording: use the monitor configuration and baseline stored in it")
    parser.add_argument("--learn", type=int, default=None, metavar="N",
                        help="phase I windows when no baseline is given (default 30)")
    parser.add_argument("--save-baseline", type=Path, default=None, metavar="PATH",
                        help="write the baseline phase I learned: one stream, the file PATH; several, the folder PATH "
                        "with <channel>.baseline.json each (<gearbox> for a recording); only if the whole file was read")
    parser.add_argument("--features", nargs="+", default=None, metavar="NAME", help=features_help())
    parser.add_argument("--charts", nargs="+", default=None, metavar="KIND",
                        help=default_help(MonitorNodeConfig, "charts", "chart kinds"))
    parser.add_argument("--detector", type=Path, default=None, metavar="FILE.json",
                        help="a detector preset (as gearmon monitor --detector); --features/--charts/--learn and the "
                        "geometry flags override it")
    add_geometry_arguments(parser, sample_rate=True, sample_rate_help=(
        "samples per second: required for a measurement file that does not carry its rate (CSV without a time "
        "column, .npy), checked against the file's own where it does; a recording: refuse streams of another rate"))
    add_tach_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print alarms as JSON lines (alarm schema); summary on stderr")


def monitor_node(args):
    """The monitor settings of the flags (features, charts, learn, detector, geometry) as the
    monitor node takes them, or a UsageError."""
    from services.errors import UsageError
    from services.settings import MonitorNodeConfig

    try:
        return MonitorNodeConfig(
            **{k: getattr(args, k) for k in ("learn", "features", "charts", "detector") if getattr(args, k, None) is not None},
            **geometry_settings(args),
        )
    except (ValidationError, ValueError) as exc:
        raise UsageError(_one_line(exc)) from None


def _one_line(exc: Exception) -> str:
    if isinstance(exc, ValidationError):
        return "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}".removeprefix(": ") for e in exc.errors())
    return str(exc).splitlines()[0]


def monitor_config_for(node, baseline, sample_rate: float | None, where: str):
    """The MonitorConfig of ``node`` at ``sample_rate`` with the geometry ``baseline`` was learned
    with as the base; a baseline of another geometry than the flags say is a UsageError."""
    from diagnostics.errors import GeometryError
    from services.errors import UsageError

    try:
        config = node.monitor_config(sample_rate=sample_rate, base=None if baseline is None else baseline.geometry)
        if baseline is not None:
            baseline.check_geometry(config.geometry)
    except GeometryError as exc:
        raise UsageError(f"{where}: {exc}") from None
    except (ValidationError, ValueError) as exc:
        raise UsageError(_one_line(exc)) from None
    return config


def load_baseline(path: Path, flag: str = "--baseline"):
    from services.errors import UsageError
    from services.settings import read_baseline

    try:
        return read_baseline(path)
    except ValueError as exc:
        raise UsageError(f"{flag}: {exc}") from None


def baseline_name(name: str) -> str:
    """The file a folder of baselines holds for a stream named ``name`` (a channel or a gearbox)."""
    from services.measurements import id_part

    return f"{id_part(name)}.baseline.json"


def baselines_from(path: Path | None):
    """--baseline PATH as a callable name -> Baseline | None: a file for every stream, or a folder
    of <name>.baseline.json (each loaded once, a missing one a UsageError naming it)."""
    if path is None:
        return lambda name: None
    if not path.is_dir():
        one = load_baseline(path)
        return lambda name: one
    loaded: dict = {}

    def of(name: str):
        if name not in loaded:
            loaded[name] = load_baseline(path / baseline_name(name))
        return loaded[name]

    return of


def save_baselines(baselines: list[tuple[str, object]], path: Path) -> list[Path]:
    """Write each (stream name, Baseline): one, the file ``path``; several, the folder ``path``
    with <name>.baseline.json each. All or nothing: each is written beside its place, and renamed
    into it once every one exists."""
    import os

    from services.errors import UsageError

    if not baselines:
        raise UsageError(f"--save-baseline {path}: no stream to learn a baseline from")
    if len(baselines) == 1:
        targets = [(path, baselines[0][1])]
    else:
        if path.exists() and not path.is_dir():
            raise UsageError(f"{path}: several streams need a folder for their baselines, and this is a file")
        path.mkdir(parents=True, exist_ok=True)
        targets = [(path / baseline_name(name), b) for name, b in baselines]
    temps = []
    try:
        for target, b in targets:
            tmp = target.with_name(target.name + ".tmp")
            tmp.write_text(b.model_dump_json(indent=2))
            temps.append((tmp, target))
    except OSError as exc:
        for tmp, _ in temps:
            tmp.unlink(missing_ok=True)
        raise UsageError(f"{path}: {exc.strerror or exc}; nothing written") from None
    for tmp, target in temps:
        os.replace(tmp, target)
    return [t for _, t in temps]


def learned_baselines(analysis: Analysis, name_of, path: Path) -> list[tuple[str, object]]:
    """(name, learned Baseline) of every stream; a stream that did not finish phase I is a UsageError."""
    from services.errors import UsageError

    for g in analysis.gearboxes.values():
        if g.baseline is None:
            raise UsageError(f"--save-baseline {path}: {g.gearbox} did not finish phase I ({g.windows} windows read); "
                             "give a smaller --learn or a longer part of the file; nothing written")
    return [(name_of(g), g.baseline) for g in analysis.gearboxes.values()]


def run(args) -> int:
    from services.errors import UsageError
    from services.measurements import MeasurementError, format_of

    recording = format_of(args.file) == ("mcapfile", "McapFile")
    geometry = geometry_settings(args)
    if args.from_recording and (geometry or any(v is not None for v in (args.learn, args.features, args.charts, args.detector))):
        raise UsageError("--from-recording takes the monitor settings from the recording: drop "
                         "--learn/--features/--charts/--detector and the geometry flags")
    if args.from_recording and not recording:
        raise UsageError(f"--from-recording: {args.file} is not a gearmon recording (.mcap)")
    if args.save_baseline is not None and (args.baseline is not None or args.from_recording):
        raise UsageError("--save-baseline saves what phase I learns: drop --baseline/--from-recording")
    node = monitor_node(args)
    baselines = baselines_from(args.baseline)
    out = sys.stdout
    on_alarm = (lambda a: out.write(a.model_dump_json() + "\n")) if args.json else (lambda a: out.write(a.line() + "\n"))
    if recording:
        file_only = [f"--{k.replace('_', '-')}" for k in ("channel", "tach_channel", "tach_level", "start", "end", "scale", "units")
                     if getattr(args, k) is not None]
        if file_only:
            raise UsageError(f"{' '.join(file_only)}: for measurement files; a recording carries its channels and tach")
        try:
            keys.check_gearbox_pattern(args.gearbox or "*")
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        where = f"--baseline {args.baseline}"
        one = None if args.baseline is None or args.baseline.is_dir() else baselines("")
        monitor_config = monitor_config_for(node, one, None, where)

        def config_for_rate(rate: float):
            return monitor_config_for(node, one, rate, where)

        try:
            analysis = analyze(args.file, monitor_config, baselines if args.baseline else None, args.from_recording,
                               args.gearbox or "*", on_alarm, config_for_rate=config_for_rate)
        except GeometryMismatch as exc:
            raise UsageError(f"{args.file}: {exc}") from None
        except RecordingError as exc:
            sys.stderr.write(f"gearmon analyze: error: {exc}\n")
            return 2
        name_of = lambda g: g.gearbox  # noqa: E731
    else:
        from services.measurements.source import file_source, open_source

        try:
            opened = open_source(file_source(args))
        except MeasurementError as exc:
            raise UsageError(str(exc)) from None
        except ValidationError as exc:
            e = exc.errors()[0]
            raise UsageError(f"--{str(e['loc'][0]).replace('_', '-')}: {e['msg']}") from None
        with opened:
            given = {g: baselines(ch.name) for g, ch in opened.gearboxes.items()}
            configs = {g: monitor_config_for(node, b, opened.sample_rate, f"--baseline {args.baseline}") for g, b in given.items()}
            try:
                with ReadingBar(opened.path) as bar:
                    analysis = analyze_file(opened, lambda g: configs[g], lambda g, channel: given[g],
                                            bar.around(on_alarm), progress=bar.update)
            except MeasurementError as exc:
                out.flush()
                raise UsageError(str(exc)) from None
        name_of = lambda g: g.channel  # noqa: E731
    summary = sys.stderr if args.json else sys.stdout
    summary.write("\n".join(summary_lines(analysis)) + "\n")
    if analysis.truncated:  # what is readable was analysed, and the exit code says the file is damaged
        sys.stderr.write(f"gearmon analyze: error: {args.file} is truncated ({analysis.stop_reason}); "
                         "analysed what is readable" + ("; no baseline saved" if args.save_baseline else "") + "\n")
        return 2
    if args.save_baseline is not None:
        for path in save_baselines(learned_baselines(analysis, name_of, args.save_baseline), args.save_baseline):
            summary.write(f"baseline saved: {path}\n")
    return 0
