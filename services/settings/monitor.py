"""Settings of `gearmon monitor` (and what `gearmon analyze` shares with it): which gearboxes, the
phase I or a saved baseline, a detector preset, features and charts, the gear geometry and tach,
where the state is saved; how they resolve into one diagnostics.monitor.MonitorConfig."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated

from pydantic import Field, ValidationError, field_validator, model_validator

from schemas.geometry import Geometry, GeometrySettings, TachSettings, add_geometry_arguments, add_tach_arguments, window_samples
from services.errors import UsageError
from services.settings.fields import DetectorFile, Fallback, GearboxPattern
from services.settings.flags import add_config_argument, add_session_arguments, default_help, default_text
from services.settings.node import NodeConfig

STREAM_RATE_HELP = "the stream's sample rate in Hz, refusing any other (default: the rate its chunks carry)"


def default_state_dir() -> Path:
    """Where a monitor keeps its baselines and chart states unless told: ``$XDG_STATE_HOME/gearmon``,
    else ``~/.local/state/gearmon`` (the XDG base directory rule; a relative XDG_STATE_HOME is
    ignored), so that it does not depend on the folder a node is started in."""
    xdg = os.environ.get("XDG_STATE_HOME", "")
    if xdg and Path(xdg).is_absolute():
        return Path(xdg) / "gearmon"
    try:
        return Path.home() / ".local" / "state" / "gearmon"
    except RuntimeError:  # no HOME and no passwd entry (a container's bare user id)
        raise UsageError("no --state-dir given, and neither $XDG_STATE_HOME nor a home directory to keep "
                         "the state under: give --state-dir (or state_dir in the config file)") from None


def monitor_default(field: str):
    """The default of a diagnostics.monitor.MonitorConfig field, as a flag names it (charts by kind)."""
    from diagnostics.monitor import MonitorConfig

    value = MonitorConfig.model_fields[field].get_default(call_default_factory=True)
    return [spec.chart for spec in value] if field == "charts" else value


class MonitorNodeConfig(NodeConfig, GeometrySettings, TachSettings):
    gearbox: GearboxPattern = Field("*", description="gearbox id or pattern (gb-*, *)")
    learn: Annotated[int | None, Fallback(lambda: monitor_default("learn_windows"))] = Field(
        None, ge=2, description="phase I windows when no baseline is given")
    baseline: Path | None = Field(None, description="baseline JSON file; skips phase I")
    features: Annotated[list[str] | None, Fallback(lambda: monitor_default("features"))] = Field(
        None, description="features per window")
    charts: Annotated[list[str] | None, Fallback(lambda: monitor_default("charts"))] = Field(
        None, description="chart kinds")
    detector: DetectorFile = Field(
        None, description="a detector preset (schemas/json/detector.schema.json); the fields above override it"
    )
    diagnostics: dict = Field(
        default_factory=dict,
        description="a full diagnostics.monitor.MonitorConfig (chart parameters...); the fields above override it",
    )
    state_dir: Annotated[Path | None, Fallback(lambda: f"$XDG_STATE_HOME/gearmon, else ~/.local/state/gearmon; "
                                                   f"here {default_state_dir()}")] = Field(
        default_factory=lambda: default_state_dir(), description="where baselines and chart states are saved")
    status_period: float = Field(1.0, gt=0.0)
    save_period: float = Field(5.0, gt=0.0, description="wall seconds between state saves")
    stale_after: float = Field(3.0, gt=0.0, description="wall seconds without accel from a gearbox before its sensor fault 'stale'")
    max_gearboxes: int = Field(256, ge=1, description="gearboxes watched at once; data of more is refused and counted")
    evict_after: float = Field(
        60.0, gt=0.0, description="wall seconds without accel after which a gearbox may be dropped: at once if it "
        "never made a window, else when a new gearbox needs its place",
    )
    group: str | None = Field(
        None, description="a monitor group: the monitors of one group share the gearboxes of their pattern and "
        "take over those of a member that goes (docs/streaming.md)",
    )
    replica_period: float = Field(
        0.5, gt=0.0, description="group: wall seconds between the replicas of a gearbox's state sent to its standby",
    )
    handover_wait: float = Field(
        2.0, gt=0.0, description="group: wall seconds a new owner waits for its predecessor's state before it "
        "starts from its state dir (or phase I); the data meanwhile is kept and replayed",
    )

    @field_validator("group")
    @classmethod
    def _group(cls, v: str | None) -> str | None:
        from schemas import keys

        if v is not None and not keys.is_gearbox_id(v):
            raise ValueError(f"group name {v!r} must be 1-64 characters of letters, digits, '_', '.', '-'")
        return v

    @model_validator(mode="after")
    def _learn_or_baseline(self):
        if self.learn is not None and self.baseline is not None:
            raise ValueError("give either learn or baseline, not both")
        if self.baseline is not None:
            read_baseline(self.baseline)  # one line saying what is wrong with the file
        config = self.monitor_config()  # the diagnostics settings must make a valid monitor
        if self.baseline is not None:
            from diagnostics.errors import GeometryError

            try:
                self.load_baseline().check_geometry(config.geometry)
            except GeometryError as exc:
                raise ValueError(f"baseline file {self.baseline}: {exc}") from None
        return self

    def load_baseline(self):
        """The --baseline file as a diagnostics.baseline.Baseline (None without one); a ValueError
        naming the file when it is no baseline."""
        return None if self.baseline is None else read_baseline(self.baseline)

    def monitor_config(self, sample_rate: float | None = None, base: Geometry | None = None):
        """The diagnostics.monitor.MonitorConfig of every gearbox this node watches; ``sample_rate``:
        the stream's own (when the settings do not fix it), ``base``: a baseline's geometry (default:
        the --baseline file's, so that a baseline brings the geometry it was learned with)."""
        from diagnostics.monitor import MonitorConfig

        if base is None and self.baseline is not None:
            base = self.load_baseline().geometry

        data = dict(self.diagnostics)
        if self.detector is not None:
            from schemas.detector import load_detector

            data.update(load_detector(self.detector).monitor_fields())
        data = resolve_geometry(self, data, sample_rate, base)
        data.update(self.tach_given)
        if self.features is not None:
            data["features"] = self.features
        if self.charts is not None:
            data["charts"] = [{"chart": name} for name in self.charts]
        if self.learn is not None:
            data["learn_windows"] = self.learn
        return MonitorConfig.model_validate(data)


def resolve_geometry(settings: GeometrySettings, data: dict, sample_rate: float | None = None,
                     base: Geometry | None = None) -> dict:
    """``data`` (MonitorConfig fields: a detector preset's, a [monitor.diagnostics] table's) with its
    geometry resolved: ``settings`` (the flags and TOML keys), then ``sample_rate`` (the stream's or
    file's own), then the geometry fields of ``data``, then ``base`` (a baseline's), then the paper's rig."""
    data = dict(data)
    spr = data.pop("samples_per_revolution", None)
    revolutions = data.pop("revolutions", None)
    if revolutions is not None and spr is not None:
        data["window"] = window_samples(float(revolutions), float(spr), 1.0)
        revolutions = None
    inner = GeometrySettings(
        sample_rate=data.get("sample_rate"), teeth=data.get("teeth"), shaft_hz=data.get("shaft_hz"),
        window=data.get("window"), window_revs=revolutions,
    ).geometry(base=base)
    geometry = settings.geometry(base=inner, sample_rate=sample_rate)
    return {**data, **geometry.model_dump()}


def read_baseline(path: Path):
    """The diagnostics.baseline.Baseline in a JSON file; ValueError with one line saying what is wrong."""
    from diagnostics.baseline import Baseline

    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"cannot read baseline file {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ValueError(f"baseline file {path} is not text (a JSON baseline, schemas/json/baseline.schema.json)") from None
    if not text.strip():
        raise ValueError(f"baseline file {path} is empty")
    try:
        return Baseline.model_validate_json(text)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        raise ValueError(f"baseline file {path} is not a baseline ({where + ': ' if where else ''}"
                         f"{err['msg']}; schemas/json/baseline.schema.json)") from None


def features_help() -> str:
    """The --features help of every command that charts features: each name it accepts."""
    from diagnostics.features import FEATURES
    from diagnostics.monitor import GEAR_INDICATORS, TOOTH_FEATURES

    return (f"features per window (default: {default_text(MonitorNodeConfig, 'features')}): "
            f"time domain {' '.join(FEATURES)}; "
            f"tach-synchronous {' '.join(GEAR_INDICATORS)}; per tooth (one feature per tooth, "
            f"crack_signature needs a detector preset's signature) {' '.join(TOOTH_FEATURES)}")


def add_monitor_arguments(parser) -> None:
    """`gearmon monitor`'s flags."""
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
    parser.add_argument("--group", default=None, metavar="NAME",
                        help="a monitor group: the monitors of one group (same NAME and --gearbox) share the "
                        "gearboxes among them, each owned by one, and take over those of a member that stops "
                        "or dies, with its state (docs/streaming.md, 'A monitor group')")
    parser.add_argument("--replica-period", type=float, default=None, metavar="S",
                        help=default_help(MonitorNodeConfig, "replica_period",
                                          "group: wall seconds between the state replicas sent to a gearbox's standby"))
    parser.add_argument("--handover-wait", type=float, default=None, metavar="S",
                        help=default_help(MonitorNodeConfig, "handover_wait",
                                          "group: wall seconds a new owner waits for its predecessor's state"))
    add_session_arguments(parser)
    add_config_argument(parser)
