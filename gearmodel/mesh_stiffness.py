"""Time-varying mesh stiffness k_e as a function of the pinion angle (paper Section 2.3, Figs 2 and 5).

The angle is measured in *mesh periods*: u = z1 * (pinion revolutions), so one tooth passes per
unit of u. Within each mesh period (phase p = u - floor(u)) two tooth pairs are in contact for
p in [0, eps-1) and one pair for p in [eps-1, 1); the changes between them are linear ramps of
``ramp_fraction`` mesh periods centred on p = 0 and p = eps-1 (a symmetric trapezoid, Fig 2).

A crack on pinion tooth 0 lowers k_e by the fraction ``crack`` while (u mod z1) lies in
[0, crack_mesh_periods): once per pinion revolution (Fig 5). Its edges are jumps; the integrator
is told both sides (``side``) so that it can restart the acceleration there.

With ``profile="smooth"`` the loss instead varies along the path of contact (the potential-energy
model of gearmodel.crack_stiffness) and k_e has no jump.

Only exactly rounded operations (floor, +, -, *, /, comparisons) are used, element by element,
so the value at a given angle never depends on how the samples were split into blocks.
"""

from __future__ import annotations

import numpy as np

from gearmodel.parameters import GearParameters


def two_pair_fraction(phase: np.ndarray, contact_ratio: float, ramp_fraction: float) -> np.ndarray:
    """The trapezoid normalised to 0 (one pair) .. 1 (two pairs) at mesh phase ``phase`` in [0, 1)."""
    p = np.asarray(phase, dtype=np.float64)
    e, w = contact_ratio - 1.0, ramp_fraction
    if w == 0.0:
        return np.where(p < e, 1.0, 0.0)
    # Signed ramps through 1/2 at each change of the number of pairs, clipped to [0, 1].
    # Up to the middle of the one-pair interval: the rise at p = 0 and the fall at p = eps-1;
    # after it: the rise at p = 1 that starts the next mesh period.
    first = np.minimum(0.5 + p / w, 0.5 - (p - e) / w)
    second = 0.5 + (p - 1.0) / w
    return np.clip(np.where(p < 0.5 * (1.0 + e), first, second), 0.0, 1.0)


CRACK_PROFILES = ("step", "smooth")


def mesh_stiffness(
    mesh_position: np.ndarray, params: GearParameters, crack: float = 0.0, side: str = "right",
    profile: str = "step",
) -> np.ndarray:
    """k_e (N/m) at mesh positions ``mesh_position`` (u, in mesh periods from the cracked tooth's entry).

    k_e is right-continuous: at a crack's edge the value is the one that holds from there on.
    ``side="left"`` gives the limit from before instead (the two differ only at those edges).
    ``profile``: "step" (the paper's) or "smooth" (continuous, so both sides are the same).
    """
    if not 0.0 <= crack < 1.0:
        raise ValueError(f"crack must be a fraction in [0, 1), got {crack!r}")
    if side not in ("right", "left"):
        raise ValueError(f"side must be 'right' or 'left', got {side!r}")
    if profile not in CRACK_PROFILES:
        raise ValueError(f"crack profile must be one of {', '.join(CRACK_PROFILES)}, got {profile!r}")
    u = np.asarray(mesh_position, dtype=np.float64)
    whole = np.floor(u)
    g = two_pair_fraction(u - whole, params.contact_ratio, params.ramp_fraction)
    k = params.k_min + (params.k_max - params.k_min) * g
    if crack > 0.0 and profile == "smooth":
        from gearmodel.crack_stiffness import smooth_crack_loss

        tooth_u = u - params.z1 * np.floor(u / params.z1)
        return k * (1.0 - smooth_crack_loss(tooth_u, params, crack))
    if crack > 0.0:
        tooth_u = u - params.z1 * np.floor(u / params.z1)
        D = params.crack_mesh_periods
        if side == "right":
            cracked = tooth_u < D
        else:  # (0, D], with the entry at a whole revolution seen from the one before
            cracked = ((tooth_u > 0.0) & (tooth_u <= D)) | (D >= params.z1)
        k = np.where(cracked, (1.0 - crack) * k, k)
    return k
