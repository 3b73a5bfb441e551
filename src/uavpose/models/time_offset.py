"""The camera-IMU time offset ``t_d`` in the visual pose measurement (docs/design.md 3.9).

Convention (Kalibr's ``timeshift_cam_imu``, OpenVINS's ``calib_camimu_dt``, VINS-Mono's ``td``):
a VO pose stamped ``t`` on the camera clock shows the body at ``t + t_d`` on the IMU clock. The
pose is fused at its stamp ``t``; the predicted measurement is the camera pose there advanced by
``t_d`` with the body's velocity and angular rate (gyro minus bias), to first order:

```
p_pred(t_d) = p_pred + v_WC t_d,      v_WC    = v_WB + R_WB (omega_B x p_BC)
R_pred(t_d) = R_pred Exp(omega_C t_d), omega_C = R_BC^T omega_B,  omega_B = omega_m - b_g
```

:func:`time_shifted` takes the (r, H, R) of a visual pose model that predicts the camera pose at
the stamp (``r = [p_meas - p_pred (W), Log(R_pred^T R_meas) (in the predicted C)]``, H of 15 or
n columns: :mod:`uavpose.models.visual_pose`, :mod:`uavpose.models.visual_pose_anchored`) and
returns it with the prediction advanced by ``t_d`` and ``t_d``'s column in H.
"""

from __future__ import annotations

import numpy as np

from ..filter import kernel_so3 as so3
from ..filter.eskf import Idx, NominalState
from ..filter.kernel import njit
from ..geometry import quat_to_rot, skew, so3_exp, so3_log


def camera_rates(x: NominalState, gyro_rad_s: np.ndarray, T_BC: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The camera's velocity in W ``v_WC`` [m/s] and its angular rate in C ``omega_C`` [rad/s]
    from the nominal state and the gyro sample ``gyro_rad_s`` (B, bias not removed)."""
    R_WB = quat_to_rot(x.q_WB)
    w_B = np.asarray(gyro_rad_s, float) - x.b_g
    return x.v_WB + R_WB @ np.cross(w_B, T_BC[:3, 3]), T_BC[:3, :3].T @ w_B


def time_shifted(
    meas: tuple[np.ndarray, np.ndarray, np.ndarray],
    x: NominalState,
    gyro_rad_s: np.ndarray,
    T_BC: np.ndarray,
    t_d_s: float,
    n_states: int,
    col: int | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``meas`` = (r, H, R) of a visual pose predicted at the stamp, with the prediction
    advanced by ``t_d_s`` [s]: ``r_p - v_WC t_d``, ``Log(Exp(-omega_C t_d) Exp(r_theta))``; H
    widened to ``n_states`` columns, ``t_d``'s column ``col`` (None: ``t_d`` is no state) set to
    ``[v_WC; omega_C]``, and the core columns through which ``v_WC t_d`` and ``omega_C t_d``
    depend on the state (``dv``, ``dtheta``, ``db_g``: order ``t_d``) added. R unchanged."""
    r, H, R = (np.asarray(a, float) for a in meas)
    R_WB = quat_to_rot(x.q_WB)
    R_BC, p_BC = T_BC[:3, :3], T_BC[:3, 3]
    w_B = np.asarray(gyro_rad_s, float) - x.b_g
    v_WC, w_C = camera_rates(x, gyro_rad_s, T_BC)
    out_r = np.concatenate([r[0:3] - v_WC * t_d_s, so3_log(so3_exp(-w_C * t_d_s) @ so3_exp(r[3:6]))])
    out_H = np.zeros((len(r), n_states))
    out_H[:, :H.shape[1]] = H
    out_H[0:3, Idx.v] += t_d_s * np.eye(3)
    out_H[0:3, Idx.theta] -= t_d_s * R_WB @ skew(np.cross(w_B, p_BC))
    out_H[0:3, Idx.bg] += t_d_s * R_WB @ skew(p_BC)
    out_H[3:6, Idx.bg] -= t_d_s * R_BC.T
    if col is not None:
        out_H[0:3, col] = v_WC
        out_H[3:6, col] = w_C
    return out_r, out_H, R


# ---------------------------------------------------------------- the same, compiled


def time_shifted_compiled(
    meas: tuple[np.ndarray, np.ndarray, np.ndarray],
    x: NominalState,
    gyro_rad_s: np.ndarray,
    T_BC: np.ndarray,
    t_d_s: float,
    n_states: int,
    col: int | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`time_shifted` by a numba kernel (the tests: the same to 1e-12); what the update runs
    per VO pose."""
    r, H, R = meas
    f = np.ascontiguousarray
    out_r, out_H = _shift_kernel(f(r, float), f(H, float), f(x.q_WB, float), f(x.v_WB, float), f(x.b_g, float),
                                 f(gyro_rad_s, float), f(T_BC, float), float(t_d_s), n_states, -1 if col is None else col)
    return out_r, out_H, np.asarray(R, float)


@njit(cache=True)
def _shift_kernel(r, H, q_WB, v_WB, b_g, gyro, T_BC, t_d, n, col):
    """The residual and H of :func:`time_shifted`, written out (``col`` -1: t_d is no state)."""
    R_WB = so3.quat_to_rot(q_WB)
    R_BC, p_BC = T_BC[:3, :3].copy(), T_BC[:3, 3].copy()
    w_B = gyro - b_g
    v_WC = v_WB + so3.vec3(R_WB, np.cross(w_B, p_BC))
    w_C = so3.vec3(R_BC.T.copy(), w_B)
    m = r.shape[0]
    out_r = np.empty(m)
    out_r[0:3] = r[0:3] - v_WC * t_d
    out_r[3:6] = so3.so3_log(so3.mat3(so3.so3_exp(-w_C * t_d), so3.so3_exp(r[3:6].copy())))
    out_H = np.zeros((m, n))
    out_H[:, :H.shape[1]] = H
    d_theta = so3.mat3(R_WB, so3.skew(np.cross(w_B, p_BC)))
    d_bg = so3.mat3(R_WB, so3.skew(p_BC))
    for i in range(3):
        out_H[i, 6 + i] += t_d  # Idx.v
        for j in range(3):
            out_H[i, 3 + j] -= t_d * d_theta[i, j]  # Idx.theta
            out_H[i, 12 + j] += t_d * d_bg[i, j]  # Idx.bg
            out_H[3 + i, 12 + j] -= t_d * R_BC[j, i]
    if col >= 0:
        out_H[0:3, col] = v_WC
        out_H[3:6, col] = w_C
    return out_r, out_H
