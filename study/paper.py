"""The numbers the paper reports, for side-by-side tables (sources: Table 3, Section 4.3, Table 4)."""

from __future__ import annotations

from schemas.geometry import PAPER_SHAFT_HZ, PAPER_TEETH, PAPER_WINDOW

CASES: dict[str, float] = {"healthy": 0.0, "crack1": 0.01, "crack2": 0.05, "crack3": 0.10}
"""Case name -> fractional reduction of the mesh stiffness while the cracked tooth is in mesh."""

NOISE_VARIANCES: tuple[float, ...] = (0.001, 0.002, 0.003)
CHOSEN_NOISE_VARIANCE = 0.001

WINDOW_SIZE = PAPER_WINDOW  # samples: two pinion revolutions at 22 Hz and 30.8 kHz
WINDOWS_PER_SIGNAL = 30  # 84 000 samples = 2.727 s

SNR_DB: dict[str, dict[float, float]] = {
    "healthy": {0.001: 11.8163, 0.002: 8.7586, 0.003: 6.9950},
    "crack1": {0.001: 11.8142, 0.002: 8.7812, 0.003: 7.0354},
    "crack2": {0.001: 11.8769, 0.002: 8.8540, 0.003: 7.1109},
    "crack3": {0.001: 12.0840, 0.002: 9.0398, 0.003: 7.3239},
}

DESIGN = {"cl": 0.07839, "sigma": 0.002845, "shewhart_K": 3.0, "ewma_lambda": 0.2, "ewma_L": 3.0}

# Table 4 and Section 4.4: out-of-control windows among 30, and the first signalling window (1-based).
# None where the paper reports no signal (type II error) or does not say.
TABLE4: dict[str, dict[str, dict[str, int | None]]] = {
    "shewhart": {
        "crack1": {"out_of_control": 0, "first_signal": None},
        "crack2": {"out_of_control": 1, "first_signal": 22},
        "crack3": {"out_of_control": 4, "first_signal": None},
    },
    "ewma": {
        "crack1": {"out_of_control": 1, "first_signal": 30},
        "crack2": {"out_of_control": 11, "first_signal": 6},
        "crack3": {"out_of_control": 15, "first_signal": 14},
    },
}

PINION_TEETH = PAPER_TEETH
MESH_HZ = PAPER_TEETH * PAPER_SHAFT_HZ
SHAFT_HZ = PAPER_SHAFT_HZ
