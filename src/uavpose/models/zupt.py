"""Zero velocity and fixed position while static (docs/design.md 3.5 and 5.3)."""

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
