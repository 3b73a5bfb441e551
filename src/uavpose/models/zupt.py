"""Zero velocity, fixed position and zero rate while static (docs/design.md 3.5, 5.3 and 5.5)."""

from __future__ import annotations

import numpy as np

from ..filter.eskf import Idx, NominalState


def zero_velocity_model(x: NominalState, sigma_m_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``v_WB = 0``: residual ``-v``, H selects dv."""
    H = np.zeros((3, 15))
    H[:, Idx.v] = np.eye(3)
    return -x.v_WB, H, np.eye(3) * sigma_m_s**2


def fixed_position_model(x: NominalState, p_W: np.ndarray, sigma_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``p_WB = p_W``: residual ``p_W - p``, H selects dp."""
    H = np.zeros((3, 15))
    H[:, Idx.p] = np.eye(3)
    return p_W - x.p_WB, H, np.eye(3) * sigma_m**2


def zero_rate_model(x: NominalState, gyro_mean_rad_s: np.ndarray, sigma_rad_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``omega_B = 0`` while still: the mean gyro reading is the bias; residual ``w_mean - b_g``, H selects db_g."""
    H = np.zeros((3, 15))
    H[:, Idx.bg] = np.eye(3)
    return np.asarray(gyro_mean_rad_s, dtype=float) - x.b_g, H, np.eye(3) * sigma_rad_s**2
