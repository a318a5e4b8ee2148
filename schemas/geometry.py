"""The gear geometry of a monitored stream: sample rate, pinion teeth, nominal shaft speed, window.

Every part of gearmon that cuts windows or needs the mesh frequency reads these from one place:
the paper's rig (Section 4.2.1: 30.8 kHz, a 14-tooth pinion at 22 Hz, windows of 2 800 samples =
two pinion revolutions) is only the default, named here once.

- :class:`Geometry` is the resolved geometry (every field known), as the monitor uses it and as a
  saved baseline records it (``Baseline.geometry``).
- :class:`GeometrySettings` is what a user sets (flags ``--sample-rate``, ``--teeth``,
  ``--shaft-hz``, ``--window`` / ``--window-revs`` and the same TOML keys); unset fields come from
  elsewhere (a detector preset, a baseline, the stream's own rate) and finally the paper's rig.
  :func:`add_geometry_arguments` adds the flags, identical on every command that takes them.

A window given in revolutions is rounded to whole samples: a sample rate need not be an integer
multiple of the shaft speed (e.g. 25 kHz at 23.7 Hz is 1 054.85 samples per revolution; 2
revolutions are then 2 110 samples, 0.007 % longer). The synchronous features do not depend on the
rounding: they resample each revolution in the angle domain from the tach (or the derived tach).

>>> Geometry().window, Geometry().samples_per_revolution, Geometry().mesh_hz
(2800, 1400.0, 308.0)
>>> GeometrySettings(sample_rate=25_000, shaft_hz=23.7, window_revs=2).geometry().window
2110
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

PAPER_SAMPLE_RATE = 30_800.0
"""Hz: the paper's sampling rate, 100 samples per mesh period."""
PAPER_TEETH = 14
"""Teeth of the paper's pinion."""
PAPER_SHAFT_HZ = 22.0
"""Hz: the paper's pinion speed at the stationary condition."""
PAPER_WINDOW_REVOLUTIONS = 2.0
"""Pinion revolutions per window in the paper (2 800 samples at 30.8 kHz and 22 Hz)."""


def window_samples(revolutions: float, sample_rate: float, shaft_hz: float) -> int:
    """Samples in a window of ``revolutions`` shaft revolutions, rounded to the nearest whole sample."""
    if not (revolutions > 0 and sample_rate > 0 and shaft_hz > 0):
        raise ValueError(
            f"revolutions, sample_rate and shaft_hz must be > 0, got {revolutions!r}, {sample_rate!r}, {shaft_hz!r}"
        )
    size = math.floor(revolutions * sample_rate / shaft_hz + 0.5)
    if size < 2:
        raise ValueError(
            f"a window of {revolutions:g} revolutions at {shaft_hz:g} Hz and {sample_rate:g} Hz is {size} samples; "
            "it needs at least 2"
        )
    return size


PAPER_WINDOW = window_samples(PAPER_WINDOW_REVOLUTIONS, PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ)
"""Samples per window in the paper: 2 800."""
PAPER_POINTS_PER_REVOLUTION = round(PAPER_SAMPLE_RATE / PAPER_SHAFT_HZ)
"""Samples per pinion revolution at the paper's rig (1 400), the angle-domain points of its TSA."""


class Geometry(BaseModel):
    """A stream's resolved geometry (every field known); the paper's rig by default."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    sample_rate: float = Field(PAPER_SAMPLE_RATE, gt=0, description="samples per second (Hz)")
    teeth: int = Field(PAPER_TEETH, ge=1, description="pinion teeth: the mesh is at shaft order teeth")
    shaft_hz: float = Field(PAPER_SHAFT_HZ, gt=0, description="nominal pinion speed (Hz)")
    window: int = Field(PAPER_WINDOW, ge=2, description="samples per window")

    @property
    def samples_per_revolution(self) -> float:
        """Samples per pinion revolution at the nominal speed (need not be whole)."""
        return self.sample_rate / self.shaft_hz

    @property
    def window_revolutions(self) -> float:
        """Pinion revolutions per window at the nominal speed."""
        return self.window / self.samples_per_revolution

    @property
    def mesh_hz(self) -> float:
        """Gear mesh frequency f_m = teeth x shaft speed (the paper's Eq 11)."""
        return self.teeth * self.shaft_hz

    def describe(self) -> str:
        """One line: '14 teeth at 22 Hz, 30800 Hz, windows of 2800 samples (2 revolutions)'."""
        return (f"{self.teeth} teeth at {self.shaft_hz:g} Hz, {self.sample_rate:g} Hz, "
                f"windows of {self.window} samples ({self.window_revolutions:.4g} revolutions)")

    def mismatch(self, other: Geometry) -> str | None:
        """None when ``other`` is the same geometry; else what differs, as one line."""
        differ = []
        for name in ("sample_rate", "teeth", "shaft_hz", "window"):
            mine, theirs = getattr(self, name), getattr(other, name)
            if not math.isclose(mine, theirs, rel_tol=1e-9, abs_tol=0.0):
                differ.append(f"{name} {theirs:g} (not {mine:g})")
        return None if not differ else ", ".join(differ)


class GeometrySettings(BaseModel):
    """The geometry as a user sets it; None: not set here (see :meth:`geometry`). A node's settings
    model inherits these fields, so that flags and TOML keys are the same everywhere."""

    model_config = ConfigDict(extra="forbid")

    sample_rate: float | None = Field(None, gt=0, description="sample rate (Hz); default: the file's or stream's own rate")
    teeth: int | None = Field(None, ge=1, description=f"pinion teeth (default {PAPER_TEETH})")
    shaft_hz: float | None = Field(None, gt=0, description=f"nominal pinion speed in Hz (default {PAPER_SHAFT_HZ:g})")
    window: int | None = Field(None, ge=2, description=f"samples per window (default {PAPER_WINDOW_REVOLUTIONS:g} revolutions)")
    window_revs: float | None = Field(
        None, gt=0, description="window length in pinion revolutions at the nominal speed, rounded to whole samples"
    )

    @model_validator(mode="after")
    def _one_window(self):
        if self.window is not None and self.window_revs is not None:
            raise ValueError("give the window either in samples (window) or in revolutions (window_revs), not both")
        return self

    @property
    def geometry_given(self) -> dict:
        """The geometry fields that were set."""
        return {k: getattr(self, k) for k in GEOMETRY_FLAGS if getattr(self, k) is not None}

    def geometry(self, base: Geometry | None = None, sample_rate: float | None = None) -> Geometry:
        """The resolved geometry: these settings, then ``sample_rate`` (e.g. the file's own), then
        ``base`` (e.g. a detector preset's or a baseline's geometry), then the paper's rig. A window
        not set here is ``base``'s window when the rate and speed are ``base``'s, else the same number
        of revolutions as ``base``'s window at the new rate and speed."""
        base = base if base is not None else Geometry()
        fs = self.sample_rate or sample_rate or base.sample_rate
        shaft = self.shaft_hz or base.shaft_hz
        teeth = self.teeth or base.teeth
        if self.window is not None:
            window = self.window
        elif self.window_revs is not None:
            window = window_samples(self.window_revs, fs, shaft)
        elif fs == base.sample_rate and shaft == base.shaft_hz:
            window = base.window
        else:
            window = window_samples(base.window_revolutions, fs, shaft)
        return Geometry(sample_rate=fs, teeth=teeth, shaft_hz=shaft, window=window)


GEOMETRY_FLAGS = {
    "sample_rate": "--sample-rate",
    "teeth": "--teeth",
    "shaft_hz": "--shaft-hz",
    "window": "--window",
    "window_revs": "--window-revs",
}
"""Settings field -> command-line flag: the TOML keys are the field names."""


def add_geometry_arguments(parser, sample_rate: bool = False, sample_rate_help: str | None = None) -> None:
    """Add ``--teeth``, ``--shaft-hz``, ``--window SAMPLES`` / ``--window-revs R`` (and with
    ``sample_rate`` ``--sample-rate HZ``) to an argparse parser, all defaulting to None ("not given":
    the settings model resolves the defaults, once). The same flags on every command."""
    group = parser.add_argument_group(
        "gear geometry", f"the monitored gear (default: the paper's rig, {Geometry().describe()})"
    )
    if sample_rate:
        group.add_argument("--sample-rate", type=float, default=None, metavar="HZ",
                           help=sample_rate_help or GeometrySettings.model_fields["sample_rate"].description)
    group.add_argument("--teeth", type=int, default=None, metavar="N",
                       help=f"pinion teeth Z: the mesh is at Z x shaft speed (default {PAPER_TEETH})")
    group.add_argument("--shaft-hz", type=float, default=None, metavar="F",
                       help=f"nominal pinion speed in Hz (default {PAPER_SHAFT_HZ:g})")
    window = group.add_mutually_exclusive_group()
    window.add_argument("--window", type=int, default=None, metavar="SAMPLES",
                        help=f"samples per window (default {PAPER_WINDOW_REVOLUTIONS:g} revolutions: "
                        f"{PAPER_WINDOW} at the paper's rig)")
    window.add_argument("--window-revs", type=float, default=None, metavar="R",
                        help="window length in pinion revolutions at the nominal speed, rounded to whole samples")


class TachSettings(BaseModel):
    """Where the synchronous features' revolutions come from (flags ``--tach``, ``--tach-harmonic``;
    the same TOML keys); None: not set here (the MonitorConfig default: auto, harmonic 1)."""

    model_config = ConfigDict(extra="forbid")

    tach: Literal["auto", "channel", "derived", "none"] | None = Field(
        None, description="auto (default): the tach channel when the stream has one, else derived from the "
        "signal; channel: only the tach channel; derived: the shaft angle from a mesh harmonic's phase "
        "(needs teeth and shaft speed); none: no tach",
    )
    tach_harmonic: int | None = Field(
        None, ge=1, description="derived tach: the mesh harmonic followed (default: the strongest at each lock)")

    @property
    def tach_given(self) -> dict:
        return {k: getattr(self, k) for k in TACH_FLAGS if getattr(self, k) is not None}


TACH_FLAGS = {"tach": "--tach", "tach_harmonic": "--tach-harmonic"}


def add_tach_arguments(parser) -> None:
    """Add ``--tach {auto,channel,derived,none}`` and ``--tach-harmonic N`` (default None: not given)."""
    group = parser.add_argument_group(
        "speed and angle", "the revolutions of the tach-synchronous features (TSA, FM4, NA4, per tooth)"
    )
    group.add_argument("--tach", choices=["auto", "channel", "derived", "none"], default=None,
                       help="auto (default): the stream's tach channel if it has one, else the tach derived from "
                       "the vibration (the phase of a mesh harmonic, from --teeth and --shaft-hz); channel; "
                       "derived; none")
    group.add_argument("--tach-harmonic", type=int, default=None, metavar="N",
                       help="derived tach: the mesh harmonic whose phase is followed (default: at each lock the "
                       "strongest of the first five, by order^2 x SNR)")


def geometry_settings(args) -> dict:
    """The geometry fields given on the command line (an argparse namespace), by settings name."""
    return {k: getattr(args, k) for k in (*GEOMETRY_FLAGS, *TACH_FLAGS) if getattr(args, k, None) is not None}
