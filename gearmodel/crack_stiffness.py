"""A root crack's mesh-stiffness loss along the path of contact, by the potential-energy method.

The paper's crack is a step: k_e times (1 - c) for one mesh period. The literature models a root
crack by the potential-energy method (Yang & Lin 1987; Tian 2004, MSc thesis, University of
Alberta; Wu, Zuo & Parey 2008, J. Sound Vib. 317, 1..; Chaari, Fakhfakh & Haddar 2009, Eur. J.
Mech. A/Solids 28): each tooth is a cantilever of variable section on the base circle, loaded at the
contact point along the line of action, and its compliance is the sum of its bending, shear and
axial compressive energies; the pair adds the Hertzian contact. A crack at the pinion tooth's root
(depth q, at angle nu to the centre line, Tian's straight-crack assumption) takes the material
above the crack tip out of the section: where the half-thickness h(x) exceeds h_c = h(0) - q sin nu
the section is h(x) + h_c instead of 2 h(x) (Wu et al. 2008, crack not past the centre line).
The loss therefore depends on where the contact is: small near the pinion root (short moment arm),
largest towards the tip; and the cracked pair's share of the mesh stiffness rises and falls with
the trapezoid's ramps as the tooth enters and leaves, so k_e changes continuously.

The bevel pair is taken as its equivalent (Tredgold) spur pair on the mid-face transverse section:
virtual tooth numbers z / cos(delta), mid-face module 2 r_m / z, transverse pressure angle
atan(tan(alpha_n) / cos(beta)). E and the face width scale every compliance alike and drop out of
the *relative* loss, which is all this module returns; the paper's trapezoid keeps the absolute
stiffness. The fillet-foundation term of Chaari et al. (Sainsot 2004) is left out, as in Tian and
Wu et al.

``crack`` keeps the meaning it has for the step profile, the largest fractional loss of k_e: the
crack depth q is solved so that the loss peaks at exactly ``crack`` (docs/model.md, Crack profiles).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from gearmodel.parameters import GearParameters

POISSON = 0.3  # steel (Tian 2004); E cancels in the relative loss
CRACK_ANGLE = math.radians(45.0)  # nu, the crack's angle to the tooth centre line (Tian 2004; Wu et al. 2008)
ADDENDUM = 1.0  # addendum coefficient of the equivalent spur teeth (standard full-depth teeth)
SHEAR_FACTOR = 1.2  # rectangular section
PROFILE_POINTS = 2001  # radii along each tooth's profile for the energy integrals
TABLE_POINTS = 1501  # engagement positions tabulated for the loss


def _inv(a):
    return np.tan(a) - a


class _Tooth:
    """An involute tooth of the equivalent spur gear, rooted on its base circle (Tian's assumption)."""

    def __init__(self, teeth: float, module: float, pressure_angle: float) -> None:
        self.rp = module * teeth / 2.0
        self.rb = self.rp * math.cos(pressure_angle)
        self.ra = self.rp + ADDENDUM * module
        half_pitch = math.pi / (2.0 * teeth) + _inv(pressure_angle)  # half-angle of the tooth at the base circle
        r = np.linspace(self.rb, self.ra, PROFILE_POINTS)
        alpha_r = np.arccos(np.clip(self.rb / r, -1.0, 1.0))
        self.r = r
        self.half_angle = half_pitch - _inv(alpha_r)
        self.h = r * np.sin(self.half_angle)  # half-thickness
        self.x = r * np.cos(self.half_angle) - self.rb * math.cos(half_pitch)  # from the root, along the centre line
        self.force_angle = alpha_r - self.half_angle  # between the mesh force and the normal to the centre line

    def compliance(self, r_contact: np.ndarray, crack_depth: float = 0.0) -> np.ndarray:
        """Bending + shear + axial compliance times E * face width, at contact radii ``r_contact``."""
        h, x = self.h, self.x
        if crack_depth > 0.0:
            h_c = h[0] - crack_depth * math.sin(CRACK_ANGLE)
            thick = np.where(h > h_c, h + h_c, 2.0 * h)
        else:
            thick = 2.0 * h
        inertia, area = thick**3 / 12.0, thick  # per unit face width
        g_over_e = 1.0 / (2.0 * (1.0 + POISSON))

        def cumulative(f):
            return np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(x))])

        j0, j1, j2 = cumulative(1.0 / inertia), cumulative(x / inertia), cumulative(x * x / inertia)
        ja = cumulative(1.0 / area)
        r_contact = np.asarray(r_contact, dtype=np.float64)
        at = lambda table: np.interp(r_contact, self.r, table)  # noqa: E731
        d, hp, a1 = at(x), at(h), at(self.force_angle)
        cos, sin = np.cos(a1), np.sin(a1)
        arm = d * cos - hp * sin
        bending = arm * arm * at(j0) - 2.0 * arm * cos * at(j1) + cos * cos * at(j2)
        shear = SHEAR_FACTOR * cos * cos * at(ja) / g_over_e
        axial = sin * sin * at(ja)
        return bending + shear + axial


class _Pair:
    """The equivalent spur pair: the pinion tooth's compliance along its path of contact."""

    def __init__(self, params: GearParameters) -> None:
        alpha_t = math.atan(math.tan(params.pressure_angle) / math.cos(params.spiral_angle))
        m = 2.0 * params.mean_radius_1 / params.z1
        self.pinion = _Tooth(params.z1 / math.cos(params.pitch_angle_1), m, alpha_t)
        self.wheel = _Tooth(params.z2 / math.cos(params.pitch_angle_2), m, alpha_t)
        p, w = self.pinion, self.wheel
        line = (p.rp + w.rp) * math.sin(alpha_t)  # between the base-circle tangent points
        self.start = line - math.sqrt(w.ra**2 - w.rb**2)  # pinion roll distance where contact starts
        self.end = math.sqrt(p.ra**2 - p.rb**2)
        if self.start < 0.0:
            raise ValueError("the equivalent spur pair interferes: contact would start below the pinion base circle")
        self.line = line
        self.hertz = 4.0 * (1.0 - POISSON**2) / math.pi  # times E * face width

    def compliance(self, s: np.ndarray, crack_depth: float = 0.0) -> np.ndarray:
        """Pair compliance (times E * face width) at engagement fraction s in [0, 1] (root to tip)."""
        roll = self.start + np.clip(s, 0.0, 1.0) * (self.end - self.start)
        r1 = np.hypot(self.pinion.rb, roll)
        r2 = np.hypot(self.wheel.rb, self.line - roll)
        return self.hertz + self.pinion.compliance(r1, crack_depth) + self.wheel.compliance(r2)


def _engagement_share(tooth_u: np.ndarray, contact_ratio: float, ramp_fraction: float) -> np.ndarray:
    """How much of its full stiffness a pair carries at tooth_u mesh periods after its entry: the
    trapezoid's rise around 0, its fall around the exit at contact_ratio, 1 between."""
    w = ramp_fraction
    rise = np.ones_like(tooth_u) if w == 0.0 else np.clip(0.5 + tooth_u / w, 0.0, 1.0)
    fall = np.ones_like(tooth_u) if w == 0.0 else np.clip(0.5 - (tooth_u - contact_ratio) / w, 0.0, 1.0)
    inside = (tooth_u >= 0.0) & (tooth_u < contact_ratio)
    return np.where(w == 0.0, inside.astype(float), np.minimum(rise, fall))


def _loss_table(params: GearParameters, crack_depth: float) -> tuple[np.ndarray, np.ndarray]:
    """(tooth_u, fractional loss of k_e) over the cracked tooth's engagement and its ramps."""
    pair = _Pair(params)
    eps, w = params.contact_ratio, params.ramp_fraction
    u = np.linspace(-0.5 * w, eps + 0.5 * w, TABLE_POINTS)
    share = _engagement_share(u, eps, w)
    healthy = 1.0 / pair.compliance(u / eps)
    cracked = 1.0 / pair.compliance(u / eps, crack_depth)
    # The pairs in contact at u: the cracked one and those one, two.. mesh periods before/after it.
    total = np.zeros_like(u)
    for j in range(-3, 4):
        uj = u - j
        total += _engagement_share(uj, eps, w) * 1.0 / pair.compliance(np.clip(uj / eps, 0.0, 1.0))
    loss = share * (healthy - cracked) / total
    return u, loss


@functools.lru_cache(maxsize=64)
def _table_for(key: tuple, crack: float) -> tuple[np.ndarray, np.ndarray, float]:
    params = GearParameters(**dict(key))
    if crack == 0.0:
        u = np.array([0.0, 1.0])
        return u, np.zeros(2), 0.0
    thickness = 2.0 * _Pair(params).pinion.h[0]
    # The deepest crack this section model allows reaches the centre line (h_c = 0).
    deepest = 0.999 * (thickness / 2.0) / math.sin(CRACK_ANGLE)
    lo, hi = 0.0, deepest
    if _loss_table(params, hi)[1].max() < crack:
        raise ValueError(f"crack {crack!r} is beyond the smooth profile's reach (a crack to the tooth's centre "
                         f"line loses {_loss_table(params, hi)[1].max():.3f} of k_e at most)")
    for _ in range(40):  # bisection on the depth: the peak loss grows with it
        mid = 0.5 * (lo + hi)
        if _loss_table(params, mid)[1].max() < crack:
            lo = mid
        else:
            hi = mid
    u, loss = _loss_table(params, hi)
    loss = loss * (crack / loss.max())  # the last bisection step's residual, removed
    u.setflags(write=False)
    loss.setflags(write=False)
    return u, loss, hi


def _key(params: GearParameters) -> tuple:
    names = ("z1", "z2", "pitch_angle_1", "pitch_angle_2", "pressure_angle_deg", "spiral_angle",
             "pitch_radius_1", "pitch_radius_2", "face_width", "contact_ratio", "ramp_fraction")
    return tuple((n, getattr(params, n)) for n in names)


def crack_depth(params: GearParameters, crack: float) -> float:
    """The root crack depth (m) whose peak loss of k_e is ``crack``."""
    return _table_for(_key(params), float(crack))[2]


def smooth_crack_loss(tooth_u: np.ndarray, params: GearParameters, crack: float) -> np.ndarray:
    """Fractional loss of k_e at tooth_u (mesh periods from the cracked tooth's entry, in [0, z1))."""
    u, loss, _ = _table_for(_key(params), float(crack))
    tooth_u = np.asarray(tooth_u, dtype=np.float64)
    # Before its entry the tooth is near the end of the revolution: tooth_u - z1 in [-w/2, 0).
    wrapped = np.where(tooth_u > params.z1 - params.ramp_fraction, tooth_u - params.z1, tooth_u)
    return np.interp(wrapped, u, loss, left=0.0, right=0.0)
