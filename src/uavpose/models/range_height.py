"""Range-sensor height over flat ground (docs/design.md 3.5, beyond the paper).

The sensor at ``p_WR = p_WB + R_WB p_BR`` looks along its +z; over flat ground at height
``ground_z_m`` a reading r gives ``h = r (-e_z^T R_WR e_z)`` = ``p_WR,z - ground_z_m``.
"""

from __future__ import annotations

import numpy as np

from ..filter.eskf import Idx, NominalState
from ..geometry import quat_to_rot, skew

E_Z = np.array([0.0, 0.0, 1.0])


def tilt_cosine(R_WB: np.ndarray, T_BR: np.ndarray) -> float:
    """``-e_z^T R_WR e_z``: the cosine between the beam and straight down (1 when level)."""
    return float(-(R_WB @ T_BR[:3, :3] @ E_Z)[2])


def range_height_model(
    x: NominalState, range_m: float, T_BR: np.ndarray, ground_z_m: float, sigma_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual of the sensor height, H (1x15), R. The beam tilt uses the filter's attitude."""
    R_WB = quat_to_rot(x.q_WB)
    p_BR = T_BR[:3, 3]
    h_meas = range_m * tilt_cosine(R_WB, T_BR)
    h_hat = x.p_WB[2] + (R_WB @ p_BR)[2] - ground_z_m
    H = np.zeros((1, 15))
    H[0, Idx.p] = E_Z
    H[0, Idx.theta] = -(R_WB @ skew(p_BR))[2]
    # d(h_meas)/d(theta): the measured height also moves with the tilt estimate
    R_BR = T_BR[:3, :3]
    H[0, Idx.theta] -= range_m * (R_WB @ skew(R_BR @ E_Z))[2]
    return np.array([h_meas - h_hat]), H, np.array([[sigma_m**2]])
