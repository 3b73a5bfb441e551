"""Visual pose measurement through the camera-IMU extrinsics (docs/design.md 3.4; the paper's (P28)-(P30),
corrected: the attitude residual is a 3-vector and its H block is ``R_BC^T``, not ``I``)."""

from __future__ import annotations

import numpy as np

from ..filter import kernel_so3 as so3
from ..filter.eskf import Idx, NominalState
from ..filter.kernel import njit
from ..geometry import quat_to_rot, skew, so3_log


def vo_to_world(p_VC: np.ndarray, R_VC: np.ndarray, scale: float, T_WV: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``p~_WC = R_WV lambda p_VC + p_WV``, ``R~_WC = R_WV R_VC`` (docs/design.md 3.4)."""
    R_WV = T_WV[:3, :3]
    return R_WV @ (scale * p_VC) + T_WV[:3, 3], R_WV @ R_VC


def visual_pose_model(
    x: NominalState,
    p_WC_meas: np.ndarray,
    R_WC_meas: np.ndarray,
    T_BC: np.ndarray,
    sigma_p_m: float,
    sigma_theta_rad: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual ``[r_p, r_theta]``, H (6x15) and R of a camera pose already put in W."""
    R_WB = quat_to_rot(x.q_WB)
    R_BC, p_BC = T_BC[:3, :3], T_BC[:3, 3]
    p_WC_hat = x.p_WB + R_WB @ p_BC
    R_WC_hat = R_WB @ R_BC
    r = np.concatenate([p_WC_meas - p_WC_hat, so3_log(R_WC_hat.T @ R_WC_meas)])
    H = np.zeros((6, 15))
    H[0:3, Idx.p] = np.eye(3)
    H[0:3, Idx.theta] = -R_WB @ skew(p_BC)
    H[3:6, Idx.theta] = R_BC.T
    R = np.diag(np.r_[np.full(3, sigma_p_m**2), np.full(3, sigma_theta_rad**2)])
    return r, H, R


def visual_pose_model_compiled(
    x: NominalState,
    p_WC_meas: np.ndarray,
    R_WC_meas: np.ndarray,
    T_BC: np.ndarray,
    sigma_p_m: float,
    sigma_theta_rad: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`visual_pose_model` by a numba kernel (the tests: the same to 1e-12); what the update
    runs per VO pose."""
    f = np.ascontiguousarray
    return _visual_pose_kernel(f(x.p_WB, float), f(x.q_WB, float), f(p_WC_meas, float), f(R_WC_meas, float),
                               f(T_BC, float), float(sigma_p_m), float(sigma_theta_rad))


@njit(cache=True)
def _visual_pose_kernel(p_WB, q_WB, p_WC_meas, R_WC_meas, T_BC, sigma_p_m, sigma_theta_rad):
    R_WB = so3.quat_to_rot(q_WB)
    R_BC, p_BC = T_BC[:3, :3].copy(), T_BC[:3, 3].copy()
    R_WC_hat = so3.mat3(R_WB, R_BC)
    r = np.empty(6)
    r[0:3] = p_WC_meas - (p_WB + so3.vec3(R_WB, p_BC))
    r[3:6] = so3.so3_log(so3.mat3(R_WC_hat.T.copy(), R_WC_meas))
    H = np.zeros((6, 15))
    H[0:3, 3:6] = -so3.mat3(R_WB, so3.skew(p_BC))  # the core's dtheta: Idx.theta, columns 3-5
    H[3:6, 3:6] = R_BC.T
    R = np.zeros((6, 6))
    for i in range(3):
        H[i, i] = 1.0  # dp: Idx.p, columns 0-2
        R[i, i] = sigma_p_m * sigma_p_m
        R[3 + i, 3 + i] = sigma_theta_rad * sigma_theta_rad
    return r, H, R
