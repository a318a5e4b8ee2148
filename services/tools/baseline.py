"""Learn one baseline from several healthy recordings: phase I pooled over files.

The healthy state of a machine spans its operating range: the same gearbox at several loads or
speeds, recorded separately. Each FILE (any format `gearmon analyze` reads) goes through the same
per-gearbox stream as analyze and the monitor (the same windows and features, in the same float32
chunks); the features of its first --learn windows (default: every window of the file, or of
--start/--end) are pooled per channel across the files, and the baseline (mu0, sigma per feature,
the normality checks, the geometry) is designed from the pool exactly as phase I designs it from
one stream. Each file's contribution is reported: its windows, and the mean and sd of each
feature in it, beside the pooled design, so that a file unlike the others shows.

--out PATH: with one channel, the baseline file PATH; with several, the folder PATH holding
<channel>.baseline.json each. Use it with `gearmon analyze --baseline` or `gearmon monitor
--baseline`. Nothing is written unless every file was read without error.

examples:
  gearmon baseline load25.csv load50.csv load75.csv --sample-rate 20000 --channel acc_x --out acc_x.json
  gearmon baseline run1.wav run2.wav --teeth 23 --shaft-hz 24.5 --window-revs 4 --out rig.json
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from schemas.geometry import add_geometry_arguments


@dataclass
class Contribution:
    """What one file gave to one channel's pool: windows, and each feature's mean and sd there."""

    file: Path
    channel: str
    gearbox: str
    windows: int = 0
    values: dict[str, list[float]] = field(default_factory=dict)

    def mean_sd(self, feature: str) -> tuple[float, float, int]:
        x = np.asarray([v for v in self.values.get(feature, []) if v is not None and math.isfinite(v)])
        if x.size == 0:
            return math.nan, math.nan, 0
        return float(x.mean()), float(x.std(ddof=1)) if x.size > 1 else math.nan, int(x.size)


def learn_pooled(sources, monitor_config, learn: int | None = None, bar=None):
    """Phase I over several files: ``sources`` are FileSource settings (or opened sources), each
    channel's features of its first ``learn`` windows (None: all) pooled by channel name.
    Returns (baselines by channel, contributions in file order); raises MeasurementError for a
    file that cannot be read as asked, InsufficientDataError for a pool a baseline cannot come from.
    ``bar(path)``: a progress bar for each file (services.tools.analyze.ReadingBar), or None."""
    from diagnostics.baseline import design_baseline
    from diagnostics.monitor import TOOTH_FEATURES, MonitorConfig
    from services.tools.analysis import analyze_file

    tooth = [n for n in monitor_config.features if n in TOOTH_FEATURES]
    if tooth:
        raise ValueError(f"{tooth[0]}: per-tooth features learn their healthy reference within one stream; "
                         "learn them with gearmon analyze --learn")
    # Phase I never ends inside a file: every window's features are read, then cut to --learn.
    collecting = MonitorConfig.model_validate({**monitor_config.model_dump(), "learn_windows": 2**31 - 1})
    contributions: list[Contribution] = []
    for source in sources:
        features: dict[str, list] = {}

        def on_feature(gearbox, sample, features=features):
            if learn is None or len(features.setdefault(gearbox, [])) < learn:
                features.setdefault(gearbox, []).append(sample.values)

        path = Path(source.path if hasattr(source, "path") else source.file)
        if bar is None:
            analysis = analyze_file(source, collecting, None, on_feature=on_feature)
        else:
            with bar(path) as b:
                analysis = analyze_file(source, collecting, None, on_feature=on_feature, progress=b.update)
        for gearbox, result in analysis.gearboxes.items():
            rows = features.get(gearbox, [])
            c = Contribution(path, result.channel, gearbox, len(rows),
                             {name: [r[name] for r in rows] for name in monitor_config.feature_names})
            contributions.append(c)
    pools: dict[str, dict[str, list[float]]] = {}
    for c in contributions:
        pool = pools.setdefault(c.channel, {name: [] for name in monitor_config.feature_names})
        for name, values in c.values.items():
            pool[name] += [v for v in values if v is not None and math.isfinite(v)]
    baselines = {}
    for channel, pool in pools.items():
        usable = {name: v for name, v in pool.items() if v}
        if not usable:
            from diagnostics.errors import InsufficientDataError

            raise InsufficientDataError(f"channel {channel!r}: no finite feature value in any file")
        baselines[channel] = design_baseline(usable, estimator=monitor_config.sigma_estimator,
                                             geometry=monitor_config.geometry)
    return baselines, contributions


def report_lines(baselines, contributions) -> list[str]:
    lines = []
    for channel, b in baselines.items():
        lines.append(f"channel {channel}: {sum(c.windows for c in contributions if c.channel == channel)} windows "
                     f"from {sum(1 for c in contributions if c.channel == channel)} file(s); {b.geometry.describe()}")
        for name, fb in b.features.items():
            lines.append(f"  {name}: pooled mu0 {fb.mu0:.6g}, sigma {fb.sigma:.6g} ({fb.estimator}, n {fb.n})"
                         + (f"; Shapiro-Wilk p {fb.normality.shapiro_wilk.p_value:.3g}" if fb.normality else ""))
            for c in contributions:
                if c.channel != channel:
                    continue
                mean, sd, n = c.mean_sd(name)
                shift = (mean - fb.mu0) / fb.sigma if n else math.nan
                lines.append(f"    {c.file}: {c.windows} windows, mean {mean:.6g}, sd {sd:.6g} "
                             f"({shift:+.2f} sigma from the pooled mu0)")
    return lines


def configure(parser) -> None:
    from services.settings import features_help
    from services.settings.source import add_file_arguments

    add_file_arguments(parser, several=True, sample_rate=False)
    parser.add_argument("--gearbox", default=None, metavar="ID",
                        help="gearbox id of the streams while learning (default: each file's stem)")
    parser.add_argument("--learn", type=int, default=None, metavar="N",
                        help="phase I windows taken from each file (default: all of them)")
    parser.add_argument("--features", nargs="+", default=None, metavar="NAME", help=features_help())
    parser.add_argument("--detector", type=Path, default=None, metavar="FILE.json",
                        help="a detector preset: its features, charts' estimator and geometry (flags override it)")
    add_geometry_arguments(parser, sample_rate=True, sample_rate_help=(
        "samples per second of every file: required where a file does not carry it, checked where it does"))
    parser.add_argument("--out", type=Path, required=True, metavar="PATH",
                        help="the baseline file (one channel), or a folder of <channel>.baseline.json (several)")


def run(args) -> int:
    from diagnostics.errors import DiagnosticsError
    from services.tools.analyze import ReadingBar, monitor_config_for, monitor_node, save_baselines
    from services.errors import UsageError
    from services.measurements import MeasurementError
    from services.measurements.source import file_source, open_source

    if args.learn is not None and args.learn < 2:
        raise UsageError(f"--learn must be at least 2 windows, got {args.learn}")
    node = monitor_node(args)
    try:
        opened = [open_source(file_source(args, path)) for path in args.file]
    except MeasurementError as exc:
        raise UsageError(str(exc)) from None
    except ValidationError as exc:
        e = exc.errors()[0]
        raise UsageError(f"--{str(e['loc'][0]).replace('_', '-')}: {e['msg']}") from None
    rates = {o.sample_rate for o in opened}
    if len(rates) > 1:
        for o in opened:
            o.close()
        raise UsageError("the files have different sample rates (" + ", ".join(f"{o.path}: {o.sample_rate:g} Hz"
                         for o in opened) + "): one baseline is for one geometry")
    config = monitor_config_for(node, None, rates.pop(), "--detector")
    try:
        baselines, contributions = learn_pooled(opened, config, args.learn, bar=ReadingBar)
    except MeasurementError as exc:
        raise UsageError(str(exc)) from None
    except (DiagnosticsError, ValueError) as exc:
        raise UsageError(str(exc).splitlines()[0]) from None
    finally:
        for o in opened:
            o.close()
    sys.stdout.write("\n".join(report_lines(baselines, contributions)) + "\n")
    for path in save_baselines(list(baselines.items()), args.out):
        sys.stdout.write(f"baseline saved: {path}\n")
    return 0
