"""Settings of the nodes that produce a gearbox's data: the simulator (`gearmon sim`, with the
realism options) and a measurement file published as live sensors (`gearmon ingest`)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.geometry import PAPER_SAMPLE_RATE
from services.settings.fields import Fallback, GearboxIdSetting, Speed
from services.settings.node import NodeConfig
from services.settings.realism import Realism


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
    """How to read a measurement file (the flags of services.measurements.source.add_file_arguments)."""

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

    speed: Speed = Field(1.0, description="multiple of real time; inf publishes as fast as possible")
    chunk: Annotated[int | None, Fallback("10 ms of samples")] = Field(
        None, ge=1, le=1_000_000, description="samples per published chunk")
    status_period: float = Field(1.0, gt=0.0, description="wall seconds between status messages")
    teeth: int | None = Field(None, ge=1, description="pinion teeth of the rig (recorded in the source record)")
    shaft_hz: float | None = Field(None, gt=0, description="nominal pinion speed of the rig, Hz (recorded in the source record)")
