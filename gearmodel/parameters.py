"""Parameters of the one-stage spiral bevel gear system (paper Table 2) and their register.

Every field carries its unit, its register status and a note in the field metadata:

- ``given``: from Table 2 or the text of the paper;
- ``derived``: follows from given values (the derivation is in the note);
- ``assumed``: not in the paper; the note says why this value and what it changes;
- ``assumed (calibrated)``: assumed, and fixed by matching a number the paper reports.

``GearParameters.register()`` lists the fields and the derived quantities the model uses
(direction cosines, mean radii, mesh frequency, ...), each with value, unit, status and note.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from schemas.geometry import PAPER_SAMPLE_RATE, PAPER_SHAFT_HZ, PAPER_TEETH

GIVEN = "given"
DERIVED = "derived"
ASSUMED = "assumed"
CALIBRATED = "assumed (calibrated)"


def _p(default: Any, unit: str, status: str, note: str, **constraints: Any) -> Any:
    return Field(default, description=note, json_schema_extra={"unit": unit, "status": status}, **constraints)


@dataclass(frozen=True)
class RegisterEntry:
    """One line of the parameter register."""

    name: str
    value: float | int | str
    unit: str
    status: str
    note: str

    def as_dict(self) -> dict[str, Any]:
        return {"value": self.value, "unit": self.unit, "status": self.status, "note": self.note}


class GearParameters(BaseModel):
    """Table 2 of the paper plus the values it leaves out (see the register)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    # --- geometry (Table 2) ---
    z1: int = _p(PAPER_TEETH, "-", GIVEN, "number of pinion teeth", gt=0)
    z2: int = _p(45, "-", GIVEN, "number of wheel teeth", gt=0)
    module: float = _p(0.0095, "m", GIVEN, "module (outer, transverse)", gt=0)
    face_width: float = _p(0.064, "m", GIVEN, "tooth face width b", gt=0)
    pitch_angle_1: float = _p(0.302, "rad", GIVEN, "pinion pitch angle delta_1 (atan(14/45) = 0.3018)", gt=0)
    pitch_angle_2: float = _p(1.269, "rad", GIVEN, "wheel pitch angle delta_2 (pi/2 - delta_1 = 1.2690)", gt=0)
    pressure_angle_deg: float = _p(20.0, "deg", GIVEN, "normal pressure angle alpha", gt=0, lt=90)
    spiral_angle: float = _p(0.480, "rad", GIVEN, "mean spiral angle beta", ge=0, lt=math.pi / 2)
    pitch_radius_1: float = _p(
        0.067, "m", GIVEN, "pinion outer pitch radius (m*z1/2 = 0.0665: the outer cone)", gt=0
    )
    pitch_radius_2: float = _p(
        0.215, "m", GIVEN, "wheel outer pitch radius (m*z2/2 = 0.2138: the outer cone)", gt=0
    )
    spiral_sign: Literal[1, -1] = _p(
        1,
        "-",
        ASSUMED,
        "sign of the sin(beta) terms of a1, a2: +1 is the paper's formula as printed; -1 is the "
        "other combination of spiral hand and direction of rotation. It changes how the mesh force "
        "splits between the x and y directions: -1 makes the pinion-y response 2.3x larger at the "
        "same torque (the calibration would absorb the level)",
    )

    # --- inertia (Table 2) ---
    mass_1: float = _p(24.7, "kg", GIVEN, "pinion mass", gt=0)
    mass_2: float = _p(122.6, "kg", GIVEN, "wheel mass", gt=0)
    inertia_1: float = _p(0.0585, "kg m^2", GIVEN, "pinion torsional moment of inertia", gt=0)
    inertia_2: float = _p(1.91, "kg m^2", GIVEN, "wheel torsional moment of inertia", gt=0)
    inertia_motor: float = _p(
        0.0585,
        "kg m^2",
        ASSUMED,
        "motor rotor inertia, not given; taken equal to the pinion's. With the receiver's it sets "
        "the two low torsional modes (38.7 Hz and 76.0 Hz) and so how long the start-up transient "
        "rings; halving or doubling it changes the healthy window STD by < 1e-4",
        gt=0,
    )
    inertia_receiver: float = _p(
        1.91,
        "kg m^2",
        ASSUMED,
        "receiver (load) inertia, not given; taken equal to the wheel's (see inertia_motor)",
        gt=0,
    )
    bending_inertia_1: float = _p(
        0.501, "kg m^2", GIVEN, "pinion bending inertia: no bending DOF in the 10-DOF model, unused", gt=0
    )
    bending_inertia_2: float = _p(
        2.07, "kg m^2", GIVEN, "wheel bending inertia: no bending DOF in the 10-DOF model, unused", gt=0
    )

    # --- stiffness (Table 2) ---
    k_x1: float = _p(1.0e9, "N/m", GIVEN, "pinion bearing stiffness, x (axial)", gt=0)
    k_y1: float = _p(8.8e9, "N/m", GIVEN, "pinion bearing stiffness, y (lateral)", gt=0)
    k_z1: float = _p(8.8e9, "N/m", GIVEN, "pinion bearing stiffness, z (lateral)", gt=0)
    k_x2: float = _p(1.3e10, "N/m", GIVEN, "wheel bearing stiffness, x (lateral)", gt=0)
    k_y2: float = _p(2.3e9, "N/m", GIVEN, "wheel bearing stiffness, y (axial)", gt=0)
    k_z2: float = _p(1.3e10, "N/m", GIVEN, "wheel bearing stiffness, z (lateral)", gt=0)
    k_theta1: float = _p(1.2e4, "N m/rad", GIVEN, "torsional stiffness of the pinion (motor) shaft", gt=0)
    k_theta2: float = _p(7.4e4, "N m/rad", GIVEN, "torsional stiffness of the wheel (receiver) shaft", gt=0)
    k_bending_1: float = _p(
        3.1e7, "N m/rad", GIVEN, "pinion bending shaft and bearing stiffness: no bending DOF, unused", gt=0
    )
    k_bending_2: float = _p(
        9.8e7, "N m/rad", GIVEN, "wheel bending shaft and bearing stiffness: no bending DOF, unused", gt=0
    )

    # --- mesh stiffness (Table 2, Fig 2) ---
    k_max: float = _p(
        2.641e7,
        "N/m",
        GIVEN,
        "mesh stiffness with two tooth pairs in contact; printed in 'Nm/rad' but the mean "
        "(N/m) is (max+min)/2, so it is N/m along the line of action",
        gt=0,
    )
    k_min: float = _p(1.671e7, "N/m", GIVEN, "mesh stiffness with one tooth pair in contact (see k_max)", gt=0)
    contact_ratio: float = _p(
        1.5,
        "-",
        DERIVED,
        "eps: two pairs in contact for (eps-1) of each mesh period. Derived from the given mean "
        "2.156e7 = k_min + (eps-1)(k_max-k_min) = (k_max+k_min)/2, hence eps = 1.5",
        gt=1,
        lt=2,
    )
    ramp_fraction: float = _p(
        0.1,
        "mesh periods",
        ASSUMED,
        "duration of each linear ramp of the trapezoid (Fig 2 shows ramps but no scale), centred on "
        "the change of the number of pairs so that the mean stays k_min+(eps-1)(k_max-k_min). Steeper "
        "ramps put more energy in the high mesh harmonics: 0.05 makes the healthy pinion-y STD 1.72x, "
        "0.2 makes it 0.53x (the calibration absorbs the level, not the spectrum's shape)",
        ge=0,
        le=0.5,
    )
    crack_mesh_periods: float = _p(
        1.0,
        "mesh periods",
        ASSUMED,
        "how long k_e stays reduced each pinion revolution, counted from the moment the cracked "
        "tooth enters the mesh: one mesh period (the paper's Fig 5 reading); 1.5 = eps would be the "
        "tooth's whole engagement, which reshapes the signature: at 10 % the 3f_m +-22 Hz sidebands "
        "grow 3.5x, the +-66 Hz ones halve, its RMS falls 7 %",
        gt=0,
    )

    # --- operation ---
    shaft_hz: float = _p(PAPER_SHAFT_HZ, "Hz", GIVEN, "pinion (input) shaft speed at the stationary condition", gt=0)
    fs: float = _p(PAPER_SAMPLE_RATE, "Hz", GIVEN, "sampling rate: 100 samples per mesh period, 1400 per pinion revolution", gt=0)
    motor_torque: float = _p(
        42.046,
        "N m",
        CALIBRATED,
        "driving torque on the motor DOF (the load is not given). The model is linear, so "
        "acceleration scales with it; chosen so that the healthy clean pinion-y window STD "
        "(2800 samples) is sqrt(0.07839^2 - 0.001) = 0.07174 m/s^2, i.e. the paper's healthy CL "
        "0.07839 once noise of variance 0.001 is added: 1 N m gives 0.0017060 m/s^2, hence "
        "42.046 N m (gearmodel.calibration; docs/model.md, Calibration)",
        gt=0,
    )

    # --- damping (Eq 7) ---
    damping_alpha: float = _p(0.05, "1/s", GIVEN, "mass-proportional Rayleigh coefficient of Eq 7", ge=0)
    damping_beta: float = _p(1.0e-4, "s", GIVEN, "stiffness-proportional Rayleigh coefficient of Eq 7 (times K_m)", ge=0)
    mesh_damping_coefficient: float = _p(
        0.06, "-", GIVEN, "Table 2 mesh damping coefficient: unused, Eq 7 defines the damping actually used", ge=0
    )
    damping_coefficient: float = _p(
        0.02, "-", GIVEN, "Table 2 damping coefficient: unused, Eq 7 defines the damping actually used", ge=0
    )

    # --- start-up ---
    transient_s: float = _p(
        5.0,
        "s",
        ASSUMED,
        "start-up time simulated from static equilibrium and discarded before t = 0. The lowest "
        "elastic mode (38.7 Hz) has modal damping rate alpha/2 + beta*w^2/2 = 2.98 1/s (time "
        "constant 0.34 s): after 5 s the transient is below 1e-6 of the steady response "
        "(measured against the periodic solution, docs/model.md)",
        ge=0,
    )

    @model_validator(mode="after")
    def _check(self) -> "GearParameters":
        if self.k_min > self.k_max:
            raise ValueError(f"k_min ({self.k_min}) must not exceed k_max ({self.k_max})")
        if self.ramp_fraction > 2 * min(self.contact_ratio - 1, 2 - self.contact_ratio):
            raise ValueError(
                f"ramp_fraction ({self.ramp_fraction}) must fit inside the one- and two-pair intervals "
                f"(at most {2 * min(self.contact_ratio - 1, 2 - self.contact_ratio):.3g} for "
                f"contact_ratio {self.contact_ratio})"
            )
        if self.crack_mesh_periods > self.z1:
            raise ValueError(f"crack_mesh_periods ({self.crack_mesh_periods}) must not exceed z1 ({self.z1})")
        return self

    # --- derived quantities ---
    @property
    def pressure_angle(self) -> float:
        return math.radians(self.pressure_angle_deg)

    @property
    def direction_cosines(self) -> tuple[float, float, float]:
        """(a1, a2, a3) of the normal mesh force (Table 1 text), with the spiral_sign convention."""
        a, b, d1 = self.pressure_angle, self.spiral_angle, self.pitch_angle_1
        sb = self.spiral_sign * math.sin(b)
        a1 = math.sin(a) * math.sin(d1) + math.cos(a) * sb * math.cos(d1)
        a2 = math.sin(a) * math.cos(d1) - math.cos(a) * sb * math.sin(d1)
        a3 = math.cos(a) * math.cos(b)
        return a1, a2, a3

    @property
    def mean_radius_1(self) -> float:
        """Mid-face pitch radius r_m1 = r_1 - (b/2) sin(delta_1)."""
        return self.pitch_radius_1 - 0.5 * self.face_width * math.sin(self.pitch_angle_1)

    @property
    def mean_radius_2(self) -> float:
        """Mid-face pitch radius r_m2 = r_2 - (b/2) sin(delta_2)."""
        return self.pitch_radius_2 - 0.5 * self.face_width * math.sin(self.pitch_angle_2)

    @property
    def receiver_torque(self) -> float:
        """Load torque that balances the motor torque: T_r = T_m r_m2 / r_m1 (no net torque on the
        rigid-body mode, so a static equilibrium exists)."""
        return self.motor_torque * self.mean_radius_2 / self.mean_radius_1

    @property
    def mesh_hz(self) -> float:
        return self.z1 * self.shaft_hz

    @property
    def wheel_hz(self) -> float:
        return self.shaft_hz * self.z1 / self.z2

    @property
    def k_mean(self) -> float:
        return self.k_min + (self.contact_ratio - 1.0) * (self.k_max - self.k_min)

    @property
    def samples_per_rev(self) -> float:
        return self.fs / self.shaft_hz

    def register(self) -> list[RegisterEntry]:
        """Every parameter and derived quantity with value, unit, status and note."""
        entries = []
        for name, field in type(self).model_fields.items():
            extra = field.json_schema_extra or {}
            entries.append(
                RegisterEntry(name, getattr(self, name), extra["unit"], extra["status"], field.description or "")
            )
        a1, a2, a3 = self.direction_cosines
        derived = [
            ("a1", a1, "-", "sin(alpha) sin(delta_1) + s cos(alpha) sin(beta) cos(delta_1), s = spiral_sign"),
            ("a2", a2, "-", "sin(alpha) cos(delta_1) - s cos(alpha) sin(beta) sin(delta_1), s = spiral_sign"),
            ("a3", a3, "-", "cos(alpha) cos(beta); a1^2 + a2^2 + a3^2 = 1"),
            ("mean_radius_1", self.mean_radius_1, "m", "r_m1 = r_1 - (b/2) sin(delta_1): mid-face, where the mean mesh force acts"),
            ("mean_radius_2", self.mean_radius_2, "m", "r_m2 = r_2 - (b/2) sin(delta_2)"),
            ("k_mean", self.k_mean, "N/m", "k_min + (eps-1)(k_max-k_min); Table 2 gives 2.156e7"),
            ("mesh_hz", self.mesh_hz, "Hz", "f_m = z1 * shaft_hz (Eq 11)"),
            ("wheel_hz", self.wheel_hz, "Hz", "shaft_hz * z1 / z2 (Table 2: 6.84)"),
            ("samples_per_rev", self.samples_per_rev, "-", "fs / shaft_hz"),
            ("receiver_torque", self.receiver_torque, "N m", "T_r = T_m r_m2 / r_m1: balances the motor torque"),
        ]
        entries += [RegisterEntry(n, v, u, DERIVED, note) for n, v, u, note in derived]
        return entries
