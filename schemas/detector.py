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
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model, model_validator
from pydantic_core import PydanticUndefined

from diagnostics.monitor_config import MonitorConfig
from schemas.geometry import PAPER_POINTS_PER_REVOLUTION, PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ

FORMAT = "gearmon-detector/1"


def _monitor_field(name: str, description: str, *, required: bool = False, optional: bool = False,
                   default: Any = PydanticUndefined) -> tuple[Any, Any]:
    """MonitorConfig's field ``name`` as a preset holds it: its type and bounds, MonitorConfig's
    default unless the preset needs its own (``required``; ``optional``: None allowed, and the
    default; ``default``), and the preset's description."""
    info = MonitorConfig.model_fields[name]
    annotation = Annotated[info.annotation, *info.metadata] if info.metadata else info.annotation
    if required:
        return annotation, Field(description=description)
    if optional:
        return annotation | None, Field(None, description=description)
    if default is PydanticUndefined:
        default = info.get_default(call_default_factory=True)
    return annotation, Field(default, description=description)


class DetectorDesign(BaseModel):
    """What every detector preset does with its fields (:data:`DetectorPreset` holds them)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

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

    def monitor_config(self) -> MonitorConfig:
        return MonitorConfig.model_validate(self.monitor_fields())

    def dumps(self) -> str:
        return json.dumps(self.model_dump(mode="json"), indent=2) + "\n"


# A detector design: the MonitorConfig fields it sets (their types and bounds are MonitorConfig's),
# its design ARL0 and its measured figures, in the order of the file.
DetectorPreset = create_model(
    "DetectorPreset",
    __base__=DetectorDesign,
    __doc__="A detector design: the MonitorConfig fields it sets, its design ARL0 and its measured figures.",
    format=(Literal["gearmon-detector/1"], Field(FORMAT, description="file format and version")),
    name=(str, Field(min_length=1, description="short name, e.g. crack-signature")),
    description=(str, Field("", description="what the detector looks for and how it was designed")),
    features=_monitor_field("features", "diagnostics.monitor feature names", required=True),
    charts=_monitor_field("charts", "chart specs, applied to every feature (per tooth)", required=True),
    learn_windows=_monitor_field("learn_windows", "phase I windows that design the baseline", required=True),
    arl0=(float, Field(gt=1.0, description="in-control ARL of the whole detector (every chart together), windows")),
    window=_monitor_field("window", "samples per window (at sample_rate and shaft_hz)"),
    teeth=_monitor_field("teeth", "pinion teeth (per-tooth features chart one bank of this many)"),
    shaft_hz=_monitor_field(
        "shaft_hz", f"nominal pinion speed (Hz) of the design (None: the paper's {PAPER_SHAFT_HZ:g})", optional=True),
    sample_rate=_monitor_field(
        "sample_rate", f"sample rate (Hz) of the design (None: the paper's {PAPER_SAMPLE_RATE:g}); "
        "at another rate the window keeps its length in revolutions", optional=True),
    points_per_revolution=_monitor_field(
        "points_per_revolution", "angle-domain points per revolution", default=PAPER_POINTS_PER_REVOLUTION),
    signature=_monitor_field(
        "signature", "crack_signature: the TSA change per unit crack fraction (points_per_revolution values)"),
    measured=(dict[str, Any], Field(default_factory=dict, description="what the design was measured to do (runs, delays, false alarms)")),
)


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
