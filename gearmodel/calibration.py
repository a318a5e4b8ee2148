"""Calibration of the unknown load: the motor torque that reproduces the paper's healthy STD level.

The model is linear in the load, so every acceleration scales with the motor torque. The paper's
healthy design gives a mean window STD of CL = 0.07839 for signals with noise of variance 0.001;
noise adds its variance to the signal's, so the clean window STD must be sqrt(CL^2 - 0.001).
The healthy clean response is periodic with one revolution and a window is two revolutions, so
every window of the steady response has the same STD and one periodic solution suffices.
"""

from __future__ import annotations

import math

import numpy as np

from gearmodel.matrices import dof_index
from gearmodel.parameters import GearParameters
from gearmodel.periodic import PeriodicResponse
from schemas.geometry import PAPER_WINDOW

PAPER_HEALTHY_CL = 0.07839  # mean healthy STD feature (Section 4.3)
PAPER_NOISE_VAR = 0.001  # the noise variance the paper chose (Section 4.1)
WINDOW = PAPER_WINDOW  # samples per window (two pinion revolutions)
TARGET_CLEAN_STD = math.sqrt(PAPER_HEALTHY_CL**2 - PAPER_NOISE_VAR)


def clean_window_std(params: GearParameters, dof: str = "y1", crack: float = 0.0) -> float:
    """STD (n-1, Eq 10) of a window of the steady clean response of one DOF."""
    response = PeriodicResponse(params, crack)
    x = response.samples(0, WINDOW)[:, dof_index(dof)]
    return float(np.std(x, ddof=1))


def calibrated_motor_torque(params: GearParameters | None = None, dof: str = "y1") -> float:
    """Motor torque (N m) whose healthy clean window STD on ``dof`` equals TARGET_CLEAN_STD."""
    params = GearParameters() if params is None else params
    return params.motor_torque * TARGET_CLEAN_STD / clean_window_std(params, dof)
