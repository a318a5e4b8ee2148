"""MonitorConfig: what the ConditionMonitor computes and charts (JSON/TOML friendly, validated).

Feature names: those of :data:`diagnostics.features.FEATURES` (time domain), of
:data:`diagnostics.indicators.GEAR_INDICATORS` (need the tach), and two per-tooth families, each
expanding into one feature per tooth, ``<family>.00`` .. ``<family>.<teeth-1>``, both linear in the
signal and measured against the healthy TSA of phase I:

- ``"tooth_residual"``: the change of each tooth sector along its own healthy shape
  (:func:`diagnostics.indicators.tooth_sector_projection`);
- ``"crack_signature"``: the matched filter for a given crack signature, moved to each tooth
  (:func:`diagnostics.signature.crack_signature_projection`): the least-squares crack fraction per
  tooth. The signature (the TSA change per unit crack fraction on the tooth meshing at the tach pulse,
  ``points_per_revolution`` values, e.g. from the model) is ``MonitorConfig.signature``.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from diagnostics.charts import ChartSpec, CusumSpec, EwmaSpec, ShewhartSpec
from diagnostics.features import FEATURES
from diagnostics.indicators import GEAR_INDICATORS
from diagnostics.sensor import SensorCheck
from diagnostics.tachless import TachlessTracker
from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ, PAPER_TEETH, PAPER_WINDOW, Geometry, window_samples

TOOTH_RESIDUAL = "tooth_residual"
CRACK_SIGNATURE = "crack_signature"
TOOTH_FEATURES = (TOOTH_RESIDUAL, CRACK_SIGNATURE)


class MonitorConfig(BaseModel):
    """What the monitor computes and charts. JSON/TOML friendly; validated on construction."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    window: int = Field(PAPER_WINDOW, ge=2, description="Window length in samples (the paper's 2800 = 2 revolutions at 22 Hz, 30.8 kHz).")
    revolutions: float | None = Field(
        None, gt=0, description="Window length in shaft revolutions instead, rounded to whole samples "
        "(with samples_per_revolution)."
    )
    samples_per_revolution: float | None = Field(
        None, gt=0, description="Samples per revolution, for `revolutions` (default sample_rate / shaft_hz)."
    )
    sample_rate: float = Field(PAPER_SAMPLE_RATE, gt=0, description="Samples per second (Hz) of the stream.")
    shaft_hz: float = Field(PAPER_SHAFT_HZ, gt=0, description="Nominal pinion speed (Hz).")
    features: list[str] = Field(default_factory=lambda: ["std"], min_length=1)
    charts: list[ChartSpec] = Field(
        default_factory=lambda: [ShewhartSpec(K=3.0), EwmaSpec(lam=0.2, L=3.0, limits="exact"), CusumSpec(k=0.5, h=5.0)],
        min_length=1,
    )
    learn_windows: int = Field(30, ge=2, description="Phase I: windows whose features design the baseline.")
    sigma_estimator: Literal["sd", "moving-range"] = "sd"
    teeth: int = Field(PAPER_TEETH, ge=1, description="Pinion teeth: mesh order of the synchronous signals.")
    points_per_revolution: int = Field(
        None, ge=8, validate_default=False,
        description="Angle-domain points per revolution (default: the multiple of teeth nearest the "
        "samples per revolution, 1400 at the paper's rig).",
    )
    tsa_revolutions: int | None = Field(
        None, ge=1, description="TSA over the last R revolutions (None: the window's own revolutions)."
    )
    signature: list[float] | None = Field(
        None,
        description="crack_signature: the TSA change per unit crack on the tooth at the tach pulse "
        "(points_per_revolution values).",
    )
    tach: Literal["auto", "channel", "derived", "none"] = Field(
        "auto", description="Where the synchronous features' revolutions come from: 'channel' the tach "
        "pulses pushed with the samples, 'derived' the shaft angle demodulated from a mesh harmonic of the "
        "signal (diagnostics.tachless, from teeth and shaft_hz), 'auto' the channel when the stream has one "
        "(pulses pushed with its first chunk, even none), else derived; 'none' no tach at all.",
    )
    tach_harmonic: int | None = Field(
        None, ge=1, description="Derived tach: the mesh harmonic whose phase is followed (None: at each lock the "
        "strongest of the first five, by order^2 x SNR).")
    tach_bandwidth: float | None = Field(
        None, gt=0, description="Derived tach: Hz of the phase demodulation (default shaft_hz / 2).")
    tach_speed_range: float | None = Field(
        None, gt=0, lt=1, description="Derived tach: the search for the harmonic covers shaft_hz x (1 +- this) "
        "(default 0.25 for the first harmonic, 0.8 / (2 harmonic + 1) above).")
    shaft_orders: int = Field(1, ge=0, description="Low shaft orders removed from the residual signal.")
    sidebands: int = Field(1, ge=0, description="Sideband orders around each mesh harmonic removed from the difference signal.")
    sensor: SensorCheck = Field(
        default_factory=SensorCheck,
        description="Sensor-fault checks of every window (diagnostics.sensor): a faulty window is neither learned nor charted.",
    )

    @model_validator(mode="before")
    @classmethod
    def _derived_sizes(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        fs = float(data.get("sample_rate", PAPER_SAMPLE_RATE))
        shaft = float(data.get("shaft_hz", PAPER_SHAFT_HZ))
        if fs > 0 and shaft > 0:
            if data.get("revolutions") is not None:
                spr = data.get("samples_per_revolution")
                spr = fs / shaft if spr is None else float(spr)
                # Whole samples: a rate that is no integer multiple of the speed rounds (schemas/geometry.py).
                data = dict(data, window=window_samples(float(data["revolutions"]), spr, 1.0))
            if data.get("points_per_revolution") is None:
                teeth = int(data.get("teeth", PAPER_TEETH))
                if teeth >= 1:
                    data = dict(data, points_per_revolution=default_points_per_revolution(fs / shaft, teeth))
        return data

    @field_validator("features")
    @classmethod
    def _known_features(cls, names: list[str]) -> list[str]:
        known = [*FEATURES, *GEAR_INDICATORS, *TOOTH_FEATURES]
        unknown = [n for n in names if n not in known]
        if unknown:
            raise ValueError(f"unknown feature(s) {unknown}; known: {', '.join(known)}")
        if len(set(names)) != len(names):
            raise ValueError(f"features are listed twice: {names}")
        return names

    @model_validator(mode="after")
    def _synchronous_parameters(self):
        if not 0 <= self.sidebands < self.teeth / 2:
            raise ValueError(f"sidebands must be in 0..{(self.teeth - 1) // 2} for {self.teeth} teeth")
        if self.teeth > self.points_per_revolution // 2:
            raise ValueError("points_per_revolution must be at least twice teeth")
        if self.tach == "none" and self.synchronous:
            raise ValueError("tach 'none' leaves the synchronous features without revolutions: "
                             "use tach auto, channel or derived")
        if self.synchronous and self.tach in ("auto", "derived"):
            self.tachless_tracker()  # the derived tach must be possible for this geometry
        tooth = [n for n in self.features if n in TOOTH_FEATURES]
        if tooth and self.points_per_revolution % self.teeth:
            raise ValueError(f"{tooth[0]} needs points_per_revolution to be a multiple of teeth")
        if CRACK_SIGNATURE in self.features:
            g = None if self.signature is None else np.asarray(self.signature, dtype=np.float64)
            if g is None or g.shape != (self.points_per_revolution,):
                raise ValueError(
                    f"crack_signature needs a signature of points_per_revolution = {self.points_per_revolution} values"
                )
            if not np.all(np.isfinite(g)) or not np.any(g):
                raise ValueError("signature must be finite and not all zero")
        return self

    @property
    def geometry(self) -> Geometry:
        """The stream geometry this monitor is configured for (a baseline records it)."""
        return Geometry(sample_rate=self.sample_rate, teeth=self.teeth, shaft_hz=self.shaft_hz, window=self.window)

    def tachless_tracker(self):
        """A new :class:`~diagnostics.tachless.TachlessTracker` for this geometry (the derived tach)."""
        return TachlessTracker(self.sample_rate, self.teeth, self.shaft_hz, harmonic=self.tach_harmonic,
                               bandwidth=self.tach_bandwidth, speed_range=self.tach_speed_range)

    @property
    def synchronous(self) -> bool:
        """Whether any feature needs the tach."""
        return any(n in GEAR_INDICATORS or n in TOOTH_FEATURES for n in self.features)

    @property
    def feature_names(self) -> list[str]:
        """The charted feature names, with the per-tooth families expanded per tooth."""
        names = []
        for n in self.features:
            names += tooth_feature_names(n, self.teeth) if n in TOOTH_FEATURES else [n]
        return names

    @property
    def chart_labels(self) -> list[str]:
        """A name per configured chart: its kind, numbered from the second of a kind ("ewma", "ewma_2")."""
        labels, seen = [], {}
        for spec in self.charts:
            seen[spec.chart] = seen.get(spec.chart, 0) + 1
            labels.append(spec.chart if seen[spec.chart] == 1 else f"{spec.chart}_{seen[spec.chart]}")
        return labels


def default_points_per_revolution(samples_per_revolution: float, teeth: int) -> int:
    """Angle-domain points per revolution: the multiple of ``teeth`` nearest the samples per
    revolution (no coarser than the time sampling), at least 8 and twice the teeth."""
    points = teeth * max(1, round(samples_per_revolution / teeth))
    while points < max(8, 2 * teeth):
        points += teeth
    return points


def tooth_feature_names(family: str, teeth: int) -> list[str]:
    """``<family>.00`` .. ``<family>.<teeth-1>``: the feature names of a per-tooth family."""
    width = max(2, len(str(teeth - 1)))
    return [f"{family}.{j:0{width}d}" for j in range(teeth)]
