"""Settings of the streaming nodes: one pydantic model per node, from ``--config FILE.toml`` with
command-line flags overriding the file.

A TOML file may hold settings for several nodes: top-level keys apply to every node that has such a
field (e.g. ``connect``), a table named after the node (``[sim]``, ``[monitor]``, ...) to that node
only. Unknown keys are errors. Every validation error names the field and where its value came from.

CLI flags are declared with ``default=None`` so that "not given" is distinguishable from "given";
the defaults live in the models, once.
"""

from __future__ import annotations

import argparse
import math
import re
import tomllib
from pathlib import Path
from typing import Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from schemas import keys
from schemas.geometry import Geometry, GeometrySettings, TachSettings, window_samples
from services.errors import UsageError
from services.realism import Realism
from services.nodes.session import DEFAULT_CONNECT, zenoh_config


STREAM_RATE_HELP = "the stream's sample rate in Hz, refusing any other (default: the rate its chunks carry)"


LogLevel = Literal["error", "warn", "info", "debug", "trace"]  # services.nodes.logs.LEVELS


class NodeConfig(BaseModel):
    """What every node shares: how it reaches Zenoh."""

    model_config = ConfigDict(extra="forbid")

    log_level: LogLevel = Field("info", description="least severe stderr lines shown (services/nodes/logs.py)")
    # None: the endpoints of the --zenoh-config file, or DEFAULT_CONNECT without a file.
    connect: list[str] | None = Field(None, description=f"router endpoints (default {DEFAULT_CONNECT})")
    listen: list[str] | None = None
    zenoh_config: Path | None = None

    @model_validator(mode="after")
    def _zenoh_config_loads(self):
        # Build the zenoh config once here so a bad file or endpoint is a settings error, not a crash.
        self.zenoh()
        return self

    def zenoh(self):
        """Clients of a router; a node that listens runs as a peer so others can connect to it."""
        connect = self.connect
        if connect is None and self.zenoh_config is None:
            connect = [DEFAULT_CONNECT]
        return zenoh_config(
            mode="peer" if self.listen else "client",
            connect=connect or (),
            listen=self.listen or (),
            zenoh_config_file=self.zenoh_config,
        )


class RouterConfig(NodeConfig):
    connect: list[str] | None = Field(None, description="other routers to chain to")
    listen: list[str] | None = Field(None, description=f"endpoints to listen on (default {DEFAULT_CONNECT})")

    def zenoh(self):
        listen = self.listen
        if listen is None and self.zenoh_config is None:
            listen = [DEFAULT_CONNECT]
        return zenoh_config(
            mode="router", connect=self.connect or (), listen=listen or (), zenoh_config_file=self.zenoh_config
        )


class SimConfig(NodeConfig, Realism):
    """The simulator node; the realism options (services.realism) are its fields too."""

    gearbox: str
    crack: float = Field(0.0, ge=0.0, lt=1.0, description="crack level after the onset (0.10 = 10 %)")
    onset: float = Field(0.0, ge=0.0, description="sensor time (s) at which the crack appears")
    noise_var: float = Field(0.001, ge=0.0)
    seed: int = Field(0, ge=0)
    speed: float = Field(1.0, gt=0.0, description="multiple of real time; inf publishes as fast as possible")
    duration: float | None = Field(None, gt=0.0, description="sensor seconds to publish; None = forever")
    chunk: int = Field(308, ge=1, le=1_000_000, description="samples per published chunk")
    status_period: float = Field(1.0, gt=0.0, description="wall seconds between status messages")

    @field_validator("gearbox")
    @classmethod
    def _gearbox(cls, v: str) -> str:
        return keys.check_gearbox_id(v)

    @model_validator(mode="after")
    def _crack_fits_the_profile(self):
        self.check_crack(self.crack)
        return self

    @field_validator("speed", mode="before")
    @classmethod
    def _speed(cls, v):
        return math.inf if isinstance(v, str) and v.strip().lower() == "max" else v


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


class FileSource(BaseModel):
    """How to read a measurement file (the flags of ``add_file_arguments``)."""

    model_config = ConfigDict(extra="forbid")

    file: Path
    sample_rate: float | None = Field(None, gt=0, description="Hz; required where the file does not carry it")
    channel: list[str] | None = Field(None, description="channels by name or 0-based index; default every channel")
    gearbox: str | None = Field(None, description="gearbox id (default: the file's stem)")
    tach_channel: str | None = Field(None, description="a pulse-train channel of the file: one pulse per pinion revolution")
    tach_level: float | None = Field(None, description="threshold of the tach channel's rising edges (default: mid-range)")
    start: float = Field(0.0, ge=0, description="seconds into the file to start at")
    end: float | None = Field(None, gt=0, description="seconds into the file to stop at")
    scale: float = Field(1.0, description="factor from the file's values to the units (e.g. V to m/s^2)")
    units: str | None = Field(None, max_length=12, description="units of the scaled samples (default: the file's, or m/s^2)")


class IngestConfig(FileSource, NodeConfig):
    """gearmon ingest: a measurement file (FileSource) published as live sensors."""

    speed: float = Field(1.0, gt=0.0, description="multiple of real time; inf publishes as fast as possible")
    chunk: int | None = Field(None, ge=1, le=1_000_000, description="samples per published chunk (default: 10 ms of samples)")
    status_period: float = Field(1.0, gt=0.0, description="wall seconds between status messages")
    teeth: int | None = Field(None, ge=1, description="pinion teeth of the rig (recorded in the source record)")
    shaft_hz: float | None = Field(None, gt=0, description="nominal pinion speed of the rig, Hz (recorded in the source record)")

    @field_validator("speed", mode="before")
    @classmethod
    def _speed(cls, v):
        return SimConfig._speed(v)


class MonitorNodeConfig(NodeConfig, GeometrySettings, TachSettings):
    gearbox: str = Field("*", description="gearbox id or pattern (gb-*, *)")
    learn: int | None = Field(None, ge=2, description="phase I windows when no baseline is given (default 30)")
    baseline: Path | None = Field(None, description="baseline JSON file; skips phase I")
    features: list[str] | None = Field(None, description="features per window (default std)")
    charts: list[str] | None = Field(None, description="chart kinds (default shewhart ewma cusum)")
    detector: Path | None = Field(
        None, description="a detector preset (schemas/json/detector.schema.json); the fields above override it"
    )
    diagnostics: dict = Field(
        default_factory=dict,
        description="a full diagnostics.monitor.MonitorConfig (chart parameters...); the fields above override it",
    )
    state_dir: Path | None = Field(Path("state"), description="where baselines and chart states are saved")
    status_period: float = Field(1.0, gt=0.0)
    save_period: float = Field(5.0, gt=0.0, description="wall seconds between state saves")
    stale_after: float = Field(3.0, gt=0.0, description="wall seconds without accel from a gearbox before its sensor fault 'stale'")
    max_gearboxes: int = Field(256, ge=1, description="gearboxes watched at once; data of more is refused and counted")
    evict_after: float = Field(
        60.0, gt=0.0, description="wall seconds without accel after which a gearbox may be dropped: at once if it "
        "never made a window, else when a new gearbox needs its place",
    )

    @field_validator("gearbox")
    @classmethod
    def _pattern(cls, v: str) -> str:
        return keys.gearbox_pattern(v)

    @field_validator("detector")
    @classmethod
    def _detector_loads(cls, v: Path | None) -> Path | None:
        if v is not None:
            from schemas.detector import load_detector

            load_detector(v)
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


class AlarmsConfig(NodeConfig):
    gearbox: str = "*"
    duration: float | None = Field(None, gt=0.0)
    count: int | None = Field(None, ge=1, description="exit after this many alarms")

    @field_validator("gearbox")
    @classmethod
    def _pattern(cls, v: str) -> str:
        return keys.gearbox_pattern(v)


class UpConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    duration: float | None = Field(40.0, gt=0.0, description="wall seconds; None = until Ctrl-C")
    out: Path = Path("gearmon-out")
    gearbox: str = "gb1"
    onset: float = Field(10.0, ge=0.0)
    crack: float = Field(0.10, ge=0.0, lt=1.0)
    speed: float = Field(1.0, gt=0.0)
    listen: str = DEFAULT_CONNECT
    learn: int = Field(30, ge=2)
    detector: Path | None = Field(None, description="detector preset passed to the monitor (its learn windows unless --learn)")
    record: bool = True
    view: bool = True
    log_level: LogLevel = Field("info", description="least severe stderr lines shown, also passed to every node")
    # A measurement file in place of the simulator (gearmon ingest), with its reading options.
    file: Path | None = Field(None, description="a measurement file published by gearmon ingest instead of the simulator")
    sample_rate: float | None = Field(None, gt=0, description="the file's sample rate, where it does not carry it")
    channel: list[str] | None = None
    tach_channel: str | None = None
    baseline: Path | None = Field(None, description="a saved baseline for the monitor (skips phase I)")
    window: int | None = Field(None, ge=2, description="samples per window (monitor)")
    window_revs: float | None = Field(None, gt=0, description="window length in revolutions (monitor)")
    teeth: int | None = Field(None, ge=1, description="pinion teeth (monitor)")
    shaft_hz: float | None = Field(None, gt=0, description="nominal pinion speed, Hz (monitor)")

    @model_validator(mode="after")
    def _file_options(self):
        if self.file is None and (self.sample_rate is not None or self.channel or self.tach_channel):
            raise ValueError("--sample-rate, --channel and --tach-channel go with --file")
        if self.file is not None and self.model_fields_set & {"crack", "onset"}:
            raise ValueError("--crack and --onset are the simulator's: a --file is published as it is")
        if self.baseline is not None and "learn" in self.model_fields_set:
            raise ValueError("give either --learn or --baseline, not both")
        return self

    @field_validator("gearbox")
    @classmethod
    def _gearbox(cls, v: str) -> str:
        return keys.check_gearbox_id(v)

    @field_validator("detector")
    @classmethod
    def _detector_loads(cls, v: Path | None) -> Path | None:
        return MonitorNodeConfig._detector_loads(v)

    @property
    def learn_windows(self) -> int:
        """Phase I of the monitor: --learn if given, else the detector's, else the default."""
        if self.detector is not None and "learn" not in self.model_fields_set:
            from schemas.detector import load_detector

            return load_detector(self.detector).learn_windows
        return self.learn

    @field_validator("speed", mode="before")
    @classmethod
    def _speed(cls, v):
        return math.inf if isinstance(v, str) and v.strip().lower() == "max" else v


Model = TypeVar("Model", bound=BaseModel)


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    """--config, and --log-level (services.nodes.logs), which every node takes."""
    parser.add_argument(
        "--config", metavar="FILE.toml", default=None,
        help="settings file (top-level keys for every node, a [<command>] table for this one); flags override it",
    )
    add_log_level_argument(parser)


def add_log_level_argument(parser: argparse.ArgumentParser) -> None:
    from services.nodes.logs import DEFAULT_LEVEL, LEVELS

    parser.add_argument(
        "--log-level", choices=LEVELS, default=None,
        help=f"the least severe lines shown on stderr, every line time-stamped (default: {DEFAULT_LEVEL}); "
        "debug and trace add Zenoh's own log (RUST_LOG, when set, decides Zenoh's instead)",
    )


# The commands that read a --config file: table name -> (module, settings model). A file's tables
# must be among them, and a top-level key must be a setting of at least one of them.
SECTIONS: dict[str, tuple[str, str]] = {
    "router": ("services.config", "RouterConfig"),
    "sim": ("services.config", "SimConfig"),
    "ingest": ("services.config", "IngestConfig"),
    "monitor": ("services.config", "MonitorNodeConfig"),
    "alarms": ("services.config", "AlarmsConfig"),
    "up": ("services.config", "UpConfig"),
    "record": ("services.nodes.record", "RecordConfig"),
    "replay": ("services.nodes.replay", "ReplayConfig"),
    "view": ("services.viewer.config", "ViewConfig"),
}


def _setting_of_any_node(key: str) -> bool:
    import importlib

    return any(key in getattr(importlib.import_module(module), name).model_fields for module, name in SECTIONS.values())


def read_toml(path: str | Path, section: str, model: type[BaseModel]) -> dict:
    """The settings of ``section`` in a TOML file: shared top-level keys plus its own table.

    A table that names no configurable command, or a top-level key that is no node's setting, is
    an error (a typo would otherwise be silently ignored)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise UsageError(f"--config {path}: no such file") from None
    except IsADirectoryError:
        raise UsageError(f"--config {path}: is a directory, not a TOML file") from None
    except UnicodeDecodeError:
        raise UsageError(f"--config {path}: not a text file (not UTF-8), not TOML") from None
    except OSError as exc:
        raise UsageError(f"--config {path}: cannot read: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise UsageError(f"--config {path}: not valid TOML: {exc}") from None
    shared = {}
    for key, value in data.items():
        if key in SECTIONS:
            if not isinstance(value, dict):
                raise UsageError(f"--config {path}: [{key}] must be a table")
        elif key in model.model_fields or _setting_of_any_node(key):
            if key in model.model_fields:
                shared[key] = value
        elif isinstance(value, dict):
            raise UsageError(f"--config {path}: unknown table [{key}] (tables: {', '.join(f'[{s}]' for s in SECTIONS)})")
        else:
            raise UsageError(f"--config {path}: unknown key '{key}' (no node has such a setting)")
    return {**shared, **data.get(section, {})}


def load(model: type[Model], args: argparse.Namespace, section: str) -> Model:
    """Build ``model`` from the --config file (if any) then the flags that were given."""
    from_file = read_toml(args.config, section, model) if getattr(args, "config", None) else {}
    from_flags = {
        k: v for k, v in vars(args).items() if v is not None and k in model.model_fields
    }
    try:
        settings = model.model_validate({**from_file, **from_flags})
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            if not err["loc"]:  # a check across fields: its message says what is wrong
                problems.append(err["msg"].removeprefix("Value error, "))
                continue
            field = ".".join(str(p) for p in err["loc"])
            top = str(err["loc"][0]) if err["loc"] else ""
            source = f"--{top.replace('_', '-')}" if top in from_flags else (
                f"{args.config} [{section}]" if top in from_file else "settings"
            )
            problems.append(f"field '{field}' ({source}): {err['msg'].removeprefix('Value error, ')}")
        raise UsageError("; ".join(problems)) from None
    level = getattr(settings, "log_level", None)
    if level is not None:  # a node: its stderr time-stamped and filtered, Zenoh's log on
        from services.nodes.logs import configure

        configure(level)
    return settings


def features_help(default: str = "std") -> str:
    """The --features help of every command that charts features: each name it accepts."""
    from diagnostics.features import FEATURES
    from diagnostics.monitor import GEAR_INDICATORS, TOOTH_FEATURES

    return (f"features per window (default: {default}): time domain {' '.join(FEATURES)}; "
            f"tach-synchronous {' '.join(GEAR_INDICATORS)}; per tooth (one feature per tooth, "
            f"crack_signature needs a detector preset's signature) {' '.join(TOOTH_FEATURES)}")


def default_help(model: type[BaseModel], field: str, text: str) -> str:
    """Help text with the model's default appended, so flags never repeat defaults by hand."""
    info = model.model_fields[field]
    default = info.get_default(call_default_factory=True)
    if isinstance(default, list):
        default = " ".join(map(str, default)) or "none"
    if default is None:
        # A None default that something else fills (a detector preset, then the built-in value):
        # the field's description says what applies when nothing does.
        stated = re.search(r"\(default ([^)]*)\)", info.description or "")
        return text if stated is None else f"{text} (default: {stated.group(1)})"
    return f"{text} (default: {default})"
