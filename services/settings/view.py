"""Settings of `gearmon view` (services/nodes/view.py, services/viewer/)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from schemas.geometry import GeometrySettings
from services.settings.fields import Fallback, GearboxPattern
from services.settings.node import NodeConfig

# When the view only writes a file (no viewer waiting for the latest data), it sends the envelope
# and lets Rerun's batcher collect rows in large chunks: fewer, bigger chunks make a much smaller
# .rrd (each chunk carries its own Arrow schema) that loads faster; docs/benchmarks.md, ## view.
LIVE_TRACE_BATCH = 0.1
FILE_TRACE_BATCH = 10.0


class ViewConfig(NodeConfig, GeometrySettings):
    """Settings of `gearmon view`."""

    gearbox: GearboxPattern = Field("*", description="gearbox id or pattern (gb-*, *)")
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
    spectrum_window: Annotated[int | None, Fallback("the geometry's window")] = Field(
        None, ge=16, description="samples in the spectrum's FFT"
    )
    spectrum_period: float = Field(0.5, gt=0.0, description="sensor seconds between spectra")
    harmonics: int = Field(4, ge=1, description="mesh harmonics marked in the spectrum")
    sidebands: int = Field(3, ge=0, description="sidebands marked on each side of each harmonic")
    trace_seconds: float = Field(1.0, gt=0.0, description="sensor seconds of raw trace on screen")
    trace_batch: float | None = Field(
        None, ge=0.0, description=f"sensor seconds of envelope sent in one column (default: {LIVE_TRACE_BATCH:g} with a viewer, "
        f"{FILE_TRACE_BATCH:g} when only writing a file)",
    )
    queue_raw: int = Field(1024, ge=1, description="acceleration and tach messages the inbox holds before dropping")
    queue_events: int = Field(8192, ge=1, description="other messages the inbox holds before dropping")
    state_timeout: float = Field(1.0, ge=0.0, description="seconds to wait for a monitor's state (baseline)")
    state_retry: float = Field(2.0, gt=0.0, description="wall seconds before asking an unanswering monitor again")
    drops_period: float = Field(0.5, gt=0.0, description="wall seconds between drop-count updates")
    status_period: float = Field(1.0, gt=0.0, description="wall seconds between the view's own status messages")
    max_seconds: float | None = Field(None, gt=0.0, description="stop by itself after this long")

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
