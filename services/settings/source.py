"""Settings of the nodes that produce a gearbox's data: the simulator (`gearmon sim`, with the
realism options) and a measurement file published as live sensors (`gearmon ingest`)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.geometry import PAPER_SAMPLE_RATE
from services.settings.fields import Fallback, GearboxIdSetting, Speed
from services.settings.flags import add_config_argument, add_session_arguments, default_help
from services.settings.node import NodeConfig
from services.settings.realism import Realism, add_realism_arguments


class SimConfig(NodeConfig, Realism):
    """The simulator node; the realism options (services.settings.realism) are its fields too."""

    gearbox: GearboxIdSetting
    crack: float = Field(0.0, ge=0.0, lt=1.0, description="crack level after the onset (0.10 = 10 %)")
    onset: float = Field(0.0, ge=0.0, description="sensor time (s) at which the crack appears")
    noise_var: float = Field(0.001, ge=0.0)
    seed: int = Field(0, ge=0)
    speed: Speed = Field(1.0, description="multiple of real time; inf publishes as fast as possible")
    duration: Annotated[float | None, Fallback("until Ctrl-C")] = Field(
        None, gt=0.0, description="sensor seconds to publish; None = forever")
    chunk: int = Field(round(PAPER_SAMPLE_RATE / 100), ge=1, le=1_000_000, description="samples per published chunk")  # 10 ms
    status_period: float = Field(1.0, gt=0.0, description="wall seconds between status messages")

    @model_validator(mode="after")
    def _crack_fits_the_profile(self):
        self.check_crack(self.crack)
        return self


class FileSource(BaseModel):
    """How to read a measurement file (the flags of :func:`add_file_arguments`)."""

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


SAMPLE_RATE_HELP = ("samples per second; required where the file does not carry it (CSV without a time column, "
                    ".npy), checked against the file's own rate where it does")


def add_file_arguments(parser: argparse.ArgumentParser, several: bool = False, sample_rate: bool = True,
                       optional: bool = False) -> None:
    """The reading options; ``several``: FILE may be given more than once; ``sample_rate``: add
    --sample-rate (a command with the geometry flags has it there); ``optional``: FILE may come
    from the --config file instead."""
    parser.add_argument("file", type=Path, nargs="+" if several else "?" if optional else None, metavar="FILE",
                        help="a measurement file: .csv .csv.gz .txt .tsv .wav .npy .npz .mat .mcap")
    if sample_rate:
        parser.add_argument("--sample-rate", type=float, default=None, metavar="HZ", help=SAMPLE_RATE_HELP)
    parser.add_argument("--channel", action="append", default=None, metavar="NAME|INDEX",
                        help="a channel by name (CSV header, variable) or 0-based index; repeatable, each channel "
                        "its own stream <gearbox>.<channel> (default: every channel)")
    parser.add_argument("--tach-channel", default=None, metavar="NAME|INDEX",
                        help="a pulse-train channel of the file (one pulse per pinion revolution), published as /tach")
    parser.add_argument("--tach-level", type=float, default=None, metavar="V",
                        help="threshold of the tach channel's rising edges (default: halfway between its extremes)")
    parser.add_argument("--start", type=float, default=None, metavar="S", help="seconds into the file to start at (default 0)")
    parser.add_argument("--end", type=float, default=None, metavar="S", help="seconds into the file to stop at (default: its end)")
    parser.add_argument("--scale", type=float, default=None, metavar="F",
                        help="multiply the file's values by F (e.g. volts to m/s^2; default 1)")
    parser.add_argument("--units", default=None, metavar="UNIT",
                        help="units of the (scaled) samples, at most 12 ASCII characters (default: the file's, else m/s^2)")


class IngestConfig(FileSource, NodeConfig):
    """gearmon ingest: a measurement file (FileSource) published as live sensors."""

    speed: Speed = Field(1.0, description="multiple of real time; inf publishes as fast as possible")
    chunk: Annotated[int | None, Fallback("10 ms of samples")] = Field(
        None, ge=1, le=1_000_000, description="samples per published chunk")
    status_period: float = Field(1.0, gt=0.0, description="wall seconds between status messages")
    teeth: int | None = Field(None, ge=1, description="pinion teeth of the rig (recorded in the source record)")
    shaft_hz: float | None = Field(None, gt=0, description="nominal pinion speed of the rig, Hz (recorded in the source record)")


def add_sim_arguments(parser) -> None:
    """`gearmon sim`'s flags (the realism options among them)."""
    parser.add_argument("--gearbox", required=False, default=None, metavar="ID",
                        help="gearbox id (one key chunk of letters, digits, '_', '.', '-'); required")
    parser.add_argument("--crack", type=float, default=None,
                        help=default_help(SimConfig, "crack", "crack level after the onset, as a fraction (0.10 = 10 %%)"))
    parser.add_argument("--onset", type=float, default=None, metavar="SECONDS",
                        help=default_help(SimConfig, "onset", "sensor time at which the crack appears"))
    parser.add_argument("--noise-var", type=float, default=None, metavar="V",
                        help=default_help(SimConfig, "noise_var", "variance of the added measurement noise"))
    parser.add_argument("--seed", type=int, default=None, help=default_help(SimConfig, "seed", "noise seed"))
    parser.add_argument("--speed", default=None, metavar="{1,N,max}",
                        help="multiple of real time, or 'max' for as fast as possible (default: 1)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help=default_help(SimConfig, "duration", "sensor seconds to publish, then exit"))
    parser.add_argument("--chunk", type=int, default=None, metavar="SAMPLES",
                        help=default_help(SimConfig, "chunk", "samples per published chunk"))
    add_realism_arguments(parser, with_defaults=False)
    add_session_arguments(parser)
    add_config_argument(parser)


def add_ingest_arguments(parser) -> None:
    """`gearmon ingest`'s flags (the measurement file's among them)."""
    add_file_arguments(parser, optional=True)
    parser.add_argument("--gearbox", default=None, metavar="ID",
                        help="gearbox id (default: the file's stem); <ID>.<channel> for each of several channels")
    parser.add_argument("--speed", default=None, metavar="{1,N,max}",
                        help="multiple of real time, or 'max' for as fast as possible (default: 1)")
    parser.add_argument("--chunk", type=int, default=None, metavar="SAMPLES",
                        help=default_help(IngestConfig, "chunk", "samples per published chunk"))
    parser.add_argument("--teeth", type=int, default=None, metavar="N",
                        help="pinion teeth of the rig, recorded in the source record (the monitor takes its own)")
    parser.add_argument("--shaft-hz", type=float, default=None, metavar="F",
                        help="nominal pinion speed of the rig in Hz, recorded in the source record")
    add_session_arguments(parser)
    add_config_argument(parser)
