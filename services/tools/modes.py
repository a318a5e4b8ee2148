"""Natural frequencies of the gear system with the mean mesh stiffness (K_m = K_0 + k_mean V V^T),
with the Rayleigh damping ratio of each mode and the DOF that dominates its kinetic energy.
The first mode is the free rotation of the shaft chain (0 Hz).

JSON (--json): {"dofs": [...], "frequencies_hz": [...], "damping_ratios": [... null for 0 Hz],
"dominant_dofs": [...]}.
"""

from __future__ import annotations

import argparse
import json
import math


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print the modes as one JSON object")


def mode_table() -> dict:
    """The modes of the default parameters as plain lists (what --json prints)."""
    import numpy as np

    from gearmodel.matrices import DOFS, build_system, modal_damping_ratios, natural_frequencies
    from gearmodel.parameters import GearParameters

    params = GearParameters()
    system = build_system(params)
    freqs, shapes = natural_frequencies(system)
    zeta = modal_damping_ratios(freqs, params.damping_alpha, params.damping_beta)
    energy = np.diag(system.M)[:, None] * shapes**2  # kinetic-energy share of each DOF per mode
    dominant = [DOFS[i] for i in np.argmax(energy, axis=0)]
    return {
        "dofs": list(DOFS),
        "frequencies_hz": [float(f) for f in freqs],
        "damping_ratios": [None if math.isnan(z) else float(z) for z in zeta],
        "dominant_dofs": dominant,
    }


def run(args: argparse.Namespace) -> int:
    table = mode_table()
    if args.json:
        print(json.dumps(table, indent=2))
        return 0
    print("mode  frequency (Hz)  damping ratio  dominant DOF")
    for i, (f, z, d) in enumerate(zip(table["frequencies_hz"], table["damping_ratios"], table["dominant_dofs"])):
        zs = "rigid body" if z is None else f"{z:.4f}"
        print(f"{i + 1:>4}  {f:>14.2f}  {zs:>13}  {d}")
    return 0
