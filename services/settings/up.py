"""Settings of `gearmon up`: the all-in-one run, and what it passes on to each of its nodes."""

from __future__ import annotations

from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, model_validator

from services.settings.fields import DEFAULT_CONNECT, DetectorFile, GearboxIdSetting, LogLevel, Speed
from services.settings.flags import add_log_level_argument, default_help


class UpConfig(BaseModel):
    model_config = ConfigDict(extra="forbid")

    duration: float | None = Field(40.0, gt=0.0, description="wall seconds; None = until Ctrl-C")
    out: Path = Path("gearmon-out")
    gearbox: GearboxIdSetting = "gb1"
    onset: float = Field(10.0, ge=0.0)
    crack: float = Field(0.10, ge=0.0, lt=1.0)
    speed: Speed = 1.0
    listen: str = DEFAULT_CONNECT
    learn: int = Field(30, ge=2)
    detector: DetectorFile = Field(None, description="detector preset passed to the monitor (its learn windows unless --learn)")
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

    @property
    def learn_windows(self) -> int:
        """Phase I of the monitor: --learn if given, else the detector's, else the default."""
        if self.detector is not None and "learn" not in self.model_fields_set:
            from schemas.detector import load_detector

            return load_detector(self.detector).learn_windows
        return self.learn


def add_up_arguments(parser) -> None:
    """`gearmon up`'s flags."""
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help=default_help(UpConfig, "duration", "wall seconds to run; 0 = until Ctrl-C"))
    parser.add_argument("--out", type=Path, default=None, metavar="DIR",
                        help=default_help(UpConfig, "out", "folder for the state, recording and viewer file"))
    parser.add_argument("--gearbox", default=None, metavar="ID", help=default_help(UpConfig, "gearbox", "gearbox id"))
    parser.add_argument("--onset", type=float, default=None, metavar="SECONDS",
                        help=default_help(UpConfig, "onset", "sensor time at which the crack appears"))
    parser.add_argument("--crack", type=float, default=None,
                        help=default_help(UpConfig, "crack", "crack level after the onset"))
    parser.add_argument("--speed", default=None, metavar="{1,N,max}",
                        help=default_help(UpConfig, "speed", "multiple of real time"))
    parser.add_argument("--learn", type=int, default=None, metavar="N",
                        help=default_help(UpConfig, "learn", "phase I windows"))
    parser.add_argument("--detector", type=Path, default=None, metavar="FILE.json",
                        help="detector preset for the monitor (gearmon signature writes one); its learn "
                        "windows unless --learn (300 for the study's presets: give --onset after 27 s)")
    parser.add_argument("--listen", default=None, metavar="ENDPOINT",
                        help=default_help(UpConfig, "listen", "where the embedded router listens"))
    parser.add_argument("--file", type=Path, default=None, metavar="FILE",
                        help="publish this measurement file (gearmon ingest) instead of the simulator")
    parser.add_argument("--sample-rate", type=float, default=None, metavar="HZ",
                        help="--file: its sample rate, where the file does not carry it")
    parser.add_argument("--channel", action="append", default=None, metavar="NAME|INDEX",
                        help="--file: a channel to publish (repeatable; default every channel)")
    parser.add_argument("--tach-channel", default=None, metavar="NAME|INDEX", help="--file: its tach channel")
    parser.add_argument("--baseline", type=Path, default=None, metavar="FILE",
                        help="a saved baseline for the monitor instead of phase I")
    from schemas.geometry import add_geometry_arguments

    add_geometry_arguments(parser)
    parser.add_argument("--no-record", dest="record", action="store_false", default=None,
                        help="do not start the recorder")
    parser.add_argument("--no-view", dest="view", action="store_false", default=None,
                        help="do not start the viewer")
    add_log_level_argument(parser)
