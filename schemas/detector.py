"""The detector preset file: a named, documented MonitorConfig design (schemas/json/detector.schema.json).

A preset fixes what the monitor computes and charts (features, chart specs, phase I length, window,
and for ``crack_signature`` the signature itself) together with the in-control ARL it was designed
for and what the design was measured to do. ``gearmon study`` and ``gearmon signature`` write presets;
``gearmon monitor --detector FILE``, ``gearmon analyze --detector FILE`` and ``gearmon up --detector
FILE`` load them. The monitor never imports the model: the signature travels in the file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from diagnostics.charts import ChartSpec
from schemas.geometry import PAPER_POINTS_PER_REVOLUTION, PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ, PAPER_TEETH, PAPER_WINDOW

FORMAT = "gearmon-detector/1"


class DetectorPreset(BaseModel):
    """A detector design: the MonitorConfig fields it sets, its design ARL0 and its measured figures."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    format: Literal["gearmon-detector/1"] = Field(FORMAT, description="file format and version")
    name: str = Field(min_length=1, description="short name, e.g. crack-signature")
    description: str = Field("", description="what the detector looks for and how it was designed")
    features: list[str] = Field(min_length=1, description="diagnostics.monitor feature names")
    charts: list[ChartSpec] = Field(min_length=1, description="chart specs, applied to every feature (per tooth)")
    learn_windows: int = Field(ge=2, description="phase I windows that design the baseline")
    arl0: float = Field(gt=1.0, description="in-control ARL of the whole detector (every chart together), windows")
    window: int = Field(PAPER_WINDOW, ge=2, description="samples per window (at sample_rate and shaft_hz)")
    teeth: int = Field(PAPER_TEETH, ge=1, description="pinion teeth (per-tooth features chart one bank of this many)")
    shaft_hz: float | None = Field(
        None, gt=0, description=f"nominal pinion speed (Hz) of the design (None: the paper's {PAPER_SHAFT_HZ:g})"
    )
    sample_rate: float | None = Field(
        None, gt=0, description=f"sample rate (Hz) of the design (None: the paper's {PAPER_SAMPLE_RATE:g}); "
        "at another rate the window keeps its length in revolutions"
    )
    points_per_revolution: int = Field(PAPER_POINTS_PER_REVOLUTION, ge=8, description="angle-domain points per revolution")
    signature: list[float] | None = Field(
        None, description="crack_signature: the TSA change per unit crack fraction (points_per_revolution values)"
    )
    measured: dict[str, Any] = Field(
        default_factory=dict, description="what the design was measured to do (runs, delays, false alarms)"
    )

    @model_validator(mode="after")
    def _makes_a_monitor(self):
        try:
            self.monitor_config()
        except ValidationError as exc:  # one line: the first thing the monitor refuses
            err = exc.errors()[0]
            where = ".".join(str(p) for p in err["loc"])
            raise ValueError(f"not a valid monitor: {where + ': ' if where else ''}{err['msg'].removeprefix('Value error, ')}") from None
        return self

    def monitor_fields(self) -> dict:
        """The diagnostics.monitor.MonitorConfig fields this preset sets (JSON-ready)."""
        fields = {
            "features": list(self.features),
            "charts": [spec.model_dump(mode="json") for spec in self.charts],
            "learn_windows": self.learn_windows,
            "window": self.window,
            "teeth": self.teeth,
            **{k: getattr(self, k) for k in ("shaft_hz", "sample_rate") if getattr(self, k) is not None},
            "points_per_revolution": self.points_per_revolution,
        }
        if self.signature is not None:
            fields["signature"] = list(self.signature)
        return fields

    def monitor_config(self):
        from diagnostics.monitor import MonitorConfig

        return MonitorConfig.model_validate(self.monitor_fields())

    def dumps(self) -> str:
        return json.dumps(self.model_dump(mode="json"), indent=2) + "\n"


def load_detector(path: str | Path) -> DetectorPreset:
    """Read a preset file; a ValueError whose one-line message names the file and the problem."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ValueError(f"detector file {path}: {exc.strerror or exc}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"detector file {path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ValueError(f"detector file {path}: not a detector preset (needs \"format\": \"{FORMAT}\")")
    try:
        return DetectorPreset.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        msg = err["msg"].removeprefix("Value error, ")
        raise ValueError(f"detector file {path}: {where + ': ' if where else ''}{msg}") from None
