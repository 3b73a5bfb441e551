"""Magnetometer heading (docs/design.md 3.5): the yaw of the measured field, tilt-compensated with
the filter's attitude, against the yaw the world field predicts."""

from __future__ import annotations

import numpy as np

from ..filter.eskf import Idx, NominalState
from ..geometry import quat_to_rot, skew, wrap_angle


def heading_residual(m_W: np.ndarray, declination_rad: float) -> np.ndarray:
    """``[wrap(D - azimuth(m_W))]``, the azimuth east of north ``atan2(m_x, m_y)`` [rad]."""
    return np.array([wrap_angle(declination_rad - np.arctan2(m_W[0], m_W[1]))])


def mag_heading_model(
    x: NominalState, field_B: np.ndarray, declination_rad: float, sigma_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual of the horizontal field direction in W [rad], H (1x15), R.

    ``h(x) = azimuth(R_WB m_B)`` with ``azimuth(m) = atan2(m_x, m_y)`` (east of north) must equal
    the declination. With ``R = R_hat Exp(dtheta)``, ``dm_W/ddtheta = -R_hat [m_B x]``.
    """
    R_WB = quat_to_rot(x.q_WB)
    m_W = R_WB @ field_B
    r = heading_residual(m_W, declination_rad)
    horiz2 = m_W[0] ** 2 + m_W[1] ** 2
    da_dm = np.array([m_W[1], -m_W[0], 0.0]) / horiz2
    H = np.zeros((1, 15))
    H[0, Idx.theta] = da_dm @ (-R_WB @ skew(field_B))
    return r, H, np.array([[sigma_rad**2]])


def mag_yaw_model(
    x: NominalState, field_B: np.ndarray, declination_rad: float, sigma_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same residual with H on the yaw alone (docs/design.md 3.5): ``H_theta = -e_z^T R_WB``,
    the heading's derivative along the world's vertical. A field the filter cannot explain
    (iron nearby, an uncalibrated magnetometer) then turns the heading only, never the tilt
    (PX4 EKF2 fuses its magnetometer yaw the same way)."""
    R_WB = quat_to_rot(x.q_WB)
    H = np.zeros((1, 15))
    H[0, Idx.theta] = -R_WB[2]
    return heading_residual(R_WB @ field_B, declination_rad), H, np.array([[sigma_rad**2]])
