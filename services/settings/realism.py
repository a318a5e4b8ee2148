"""The simulator's realism options, one set of flags for `gearmon simulate` and `gearmon sim` (whose
TOML table takes them by the same names).

Each flag maps to a Gearbox argument (gearmodel.gearbox, gearmodel.measurement); none given is the
paper's stream to the bit. docs/model.md (Realism beyond the paper) says what each one models.
"""

from __future__ import annotations

import argparse
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.geometry import PAPER_POINTS_PER_REVOLUTION, PAPER_SAMPLE_RATE
from services.settings.fields import shown

FLAGS = ("crack_profile", "antialias", "antialias_order", "oversample", "speed_fluctuation", "fluctuation_hz",
         "tach_offset", "tach_jitter", "noise_colour")


class Realism(BaseModel):
    """The options as settings (a `gearmon sim` config table takes them by these names)."""

    model_config = ConfigDict(extra="forbid")

    crack_profile: Literal["step", "smooth"] = Field(
        "step", description="step: the paper's (k_e times 1 - crack for one mesh period); smooth: the "
                            "potential-energy root crack, its loss varying along the path of contact")
    antialias: float | None = Field(None, gt=0, lt=PAPER_SAMPLE_RATE / 2, description="anti-alias low-pass cut-off, Hz")
    antialias_order: int = Field(4, ge=1, le=12, description="Butterworth poles of the anti-alias filter")
    oversample: int = Field(4, ge=1, le=32, description="model steps per sample under the anti-alias filter")
    speed_fluctuation: float = Field(0.0, ge=0, lt=100, description="shaft speed fluctuation amplitude, percent")
    fluctuation_hz: float = Field(1.0, gt=0, description="frequency of the speed fluctuation, Hz")
    tach_offset: float = Field(0.0, ge=0, lt=float(PAPER_POINTS_PER_REVOLUTION), description="tach pulse delay after the cracked tooth's entry, samples")
    tach_jitter: float = Field(0.0, ge=0, description="SD of the tach pulse timing, samples")
    noise_colour: Literal["white", "pink", "band"] = Field("white", description="colour of the measurement noise")

    @model_validator(mode="after")
    def _fits_the_model(self):
        from gearmodel.parameters import GearParameters

        p = GearParameters()
        self.chain().check(p.fs, p.samples_per_rev)
        return self

    def check_crack(self, crack: float) -> None:
        """ValueError when the crack profile cannot give this crack (smooth: beyond the section model)."""
        if self.crack_profile == "smooth" and crack > 0.0:
            from gearmodel.crack_stiffness import crack_depth
            from gearmodel.parameters import GearParameters

            crack_depth(GearParameters(), crack)

    def chain(self):
        from gearmodel.measurement import MeasurementChain

        return MeasurementChain(antialias_hz=self.antialias, antialias_order=self.antialias_order,
                                oversample=self.oversample, tach_offset=self.tach_offset,
                                tach_jitter=self.tach_jitter, noise_colour=self.noise_colour)

    def gearbox_options(self) -> dict[str, Any]:
        """Keyword arguments of Gearbox and gearmodel.simulate."""
        return {"crack_profile": self.crack_profile, "speed_fluctuation": self.speed_fluctuation / 100.0,
                "fluctuation_hz": self.fluctuation_hz, "chain": self.chain()}

    def changed(self) -> dict[str, Any]:
        """The options that differ from the paper's (for a source record or a summary)."""
        return self.model_dump(exclude_defaults=True)


def add_realism_arguments(parser: argparse.ArgumentParser, with_defaults: bool = True) -> None:
    """The realism flags. ``with_defaults=False`` leaves every default None (a config file may fill it)."""
    group = parser.add_argument_group("realism (beyond the paper; none given: the paper's stream)")
    fields = Realism.model_fields

    def default(name):
        return fields[name].default if with_defaults else None

    def text(name, extra=""):
        return f"{fields[name].description}{extra} (default: {shown(fields[name].default)})"

    group.add_argument("--crack-profile", choices=("step", "smooth"), default=default("crack_profile"),
                       help=text("crack_profile", "; --crack is the largest fractional loss of k_e in both"))
    group.add_argument("--antialias", type=float, default=default("antialias"), metavar="HZ",
                       help=text("antialias", ": a causal Butterworth on the model integrated --oversample times "
                                              "finer, then decimated"))
    group.add_argument("--antialias-order", type=int, default=default("antialias_order"), metavar="N",
                       help=text("antialias_order"))
    group.add_argument("--oversample", type=int, default=default("oversample"), metavar="R", help=text("oversample"))
    group.add_argument("--speed-fluctuation", type=float, default=default("speed_fluctuation"), metavar="PCT",
                       help=text("speed_fluctuation", ": speed x (1 + PCT/100 sin(2 pi F t))"))
    group.add_argument("--fluctuation-hz", type=float, default=default("fluctuation_hz"), metavar="F",
                       help=text("fluctuation_hz"))
    group.add_argument("--tach-offset", type=float, default=default("tach_offset"), metavar="SAMPLES",
                       help=text("tach_offset", f", in [0, {PAPER_POINTS_PER_REVOLUTION})"))
    group.add_argument("--tach-jitter", type=float, default=default("tach_jitter"), metavar="SAMPLES",
                       help=text("tach_jitter"))
    group.add_argument("--noise-colour", choices=("white", "pink", "band"), default=default("noise_colour"),
                       help=text("noise_colour", ": pink 1/f, or band 2-5 kHz, of the same variance"))


def realism_from_args(args: argparse.Namespace) -> Realism:
    """The options of parsed flags; UsageError (one line) when they cannot hold."""
    from pydantic import ValidationError

    from services.errors import UsageError

    given = {k: getattr(args, k) for k in FLAGS if getattr(args, k, None) is not None}
    try:
        return Realism(**given)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = f"--{str(err['loc'][0]).replace('_', '-')}: " if err["loc"] else ""
        raise UsageError(f"{where}{err['msg'].removeprefix('Value error, ')}") from None
