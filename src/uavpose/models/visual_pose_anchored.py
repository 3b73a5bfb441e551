"""The visual pose with the VO's error modelled (vision.vo_error_model "markov", docs/design.md 3.4 and 7):
T_WV, the scale and the VO's own error are augmented states of the filter.

Measured (from the VO): ``p~ = p_WC0 + lambda R_WV (p_VC - p_VC0)``, ``R~ = R_WV R_VC``.
Predicted: ``p_WC + E e + t + psi + w`` and ``R_WC Exp(a_C)``: the slow position error ``e``
(``E = R_WC``, in C, or ``R_WV``, in V when the slow error lives in the map), the along-track
error ``t`` (W's x-y, when it is a state), the scale drift's error ``psi``, the position random
walk ``w`` and the attitude drift ``a_C``.

H columns beyond the core block: ``lambda R_WV [d x]`` (R_WV; ``d - e/lambda`` when e is in V),
``-I`` (p_WC0), ``-R_WV d`` (lambda), ``E`` (e), ``I`` (t, psi, w) on the position rows;
``-R_VC^T`` (R_WV) and ``J_r(a_C)`` (a_C) on the attitude rows.

Only ``theta_WV`` and ``p_WC0`` must be states: a VO error block that is absent (the white model
has none) counts as zero, and without ``lambda`` (its prior not yet known, docs/design.md 6) the
position rows use lambda = 1 and have no lambda column; the caller then fuses the attitude rows only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Mapping

import numpy as np

from ..filter import kernel_so3 as so3
from ..filter.eskf import Idx, NominalState
from ..filter.kernel import njit
from ..geometry import quat_to_rot, right_jacobian, skew, so3_exp, so3_log


@dataclass(frozen=True)
class AnchoredPoseOptions:
    """How the VO's error is modelled (from :class:`uavpose.config.VisionConfig`)."""

    slow_in_map: bool  # the slow error e lives in V (else in C)
    track_state: bool  # the along-track error t is a state (else white, in R)
    white_p_C_m: tuple[float, float, float]  # white position error per camera axis [m]
    white_theta_C_rad: tuple[float, float, float]  # white attitude error per camera axis [rad]
    track_white_m: float  # white along-track error at >= track_ref_speed_m_s [m]
    track_ref_speed_m_s: float  # [m/s]


@dataclass(frozen=True)
class AlongTrack:
    """The white along-track error's direction as the filter sees it: the horizontal direction of
    travel ``u`` in W (3,), the horizontal speed [m/s] and the variance of the angle across the
    track between u and the direction the error really lies along [rad^2]."""

    u: np.ndarray
    speed_m_s: float
    var_angle: float


def anchored_visual_pose_model(
    x: NominalState,
    aug_x: Mapping[str, np.ndarray],
    aug_slice: Callable[[str], slice],
    n_states: int,
    p_VC: np.ndarray,
    R_VC: np.ndarray,
    p_VC0: np.ndarray,
    T_BC: np.ndarray,
    opts: AnchoredPoseOptions,
    along_track: AlongTrack | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Residual ``[r_p, r_theta]``, H (6 x n_states) and R of a VO pose ``(p_VC, R_VC)`` in V.

    ``aug_x`` / ``aug_slice``: the augmented states' values and their columns in the error state;
    ``p_VC0``: the VO position at V's first frame; ``along_track``: the white along-track error's
    direction (None while hovering, or when that error is a state)."""
    R_WV, p0, lam = aug_x["theta_WV"], aug_x["p_WC0"], _scale(aug_x)
    e, a_C = _part(aug_x, "vo_slow", 3), _part(aug_x, "vo_drift_C", 3)
    t_W = np.r_[aug_x["vo_track"][:2], 0.0] if opts.track_state else np.zeros(3)  # along-track error, in W
    R_WB = quat_to_rot(x.q_WB)
    R_BC, p_BC = T_BC[:3, :3], T_BC[:3, 3]
    R_WC = R_WB @ R_BC
    E = R_WV if opts.slow_in_map else R_WC  # the slow error's frame: V (map) or C (camera)
    p_WC = x.p_WB + R_WB @ p_BC
    d = p_VC - p_VC0
    p_meas = p0 + lam * R_WV @ d
    R_meas = R_WV @ R_VC
    psi = _part(aug_x, "vo_scale_path", 3) + _part(aug_x, "vo_drift_W", 3)
    p_pred = p_WC + E @ e + t_W + psi
    R_pred = R_WC @ so3_exp(a_C)
    r = np.concatenate([p_meas - p_pred, so3_log(R_pred.T @ R_meas)])
    H = _jacobian(R_WB, R_BC, p_BC, R_WV, R_VC, E, e, a_C, p_pred, p0, lam, _columns(aug_slice, aug_x, opts),
                  n_states, opts)
    return r, H, _noise(R_WC, opts, along_track)


def _scale(aug_x: Mapping[str, np.ndarray]) -> float:
    """lambda, 1 while it is no state yet (the position rows are then not fused)."""
    return float(aug_x["lambda"][0]) if "lambda" in aug_x else 1.0


def _part(aug_x: Mapping[str, np.ndarray], name: str, k: int) -> np.ndarray:
    """The first k values of block ``name``; zeros when the model has no such block."""
    return np.asarray(aug_x[name][:k], float) if name in aug_x else np.zeros(k)


def _columns(aug_slice: Callable[[str], slice], aug_x: Mapping[str, np.ndarray], opts: AnchoredPoseOptions,
             ) -> np.ndarray:
    """First columns of theta_WV, p_WC0, lambda, vo_slow, vo_track, vo_scale_path, vo_drift_W,
    vo_drift_C in the error state; -1 for a block that is absent."""
    names = ("theta_WV", "p_WC0", "lambda", "vo_slow", "vo_track", "vo_scale_path", "vo_drift_W", "vo_drift_C")
    return np.array([aug_slice(k).start if k in aug_x and (k != "vo_track" or opts.track_state) else -1
                     for k in names], dtype=np.int64)


def _jacobian(R_WB, R_BC, p_BC, R_WV, R_VC, E, e, a_C, p_pred, p0, lam, cols, n_states,
              opts: AnchoredPoseOptions) -> np.ndarray:
    H = np.zeros((6, n_states))
    H[0:3, Idx.p] = np.eye(3)
    H[0:3, Idx.theta] = -R_WB @ skew(p_BC if opts.slow_in_map else p_BC + R_BC @ e)
    H[3:6, Idx.theta] = so3_exp(a_C).T @ R_BC.T
    th, pw, sl, es, ts, ps, ws, ds = (slice(c, c + 3) if c >= 0 else None for c in cols)
    # The scale and R_WV columns at the PREDICTED displacement, not the measured one: the
    # VO's along-track noise lies along d, and a Jacobian built from it correlates with the
    # residual and walks lambda down (errors in variables).
    d_hat = R_WV.T @ (p_pred - p0) / lam
    H[0:3, th] = lam * R_WV @ skew(d_hat - (e / lam if opts.slow_in_map else 0.0))
    H[0:3, pw] = -np.eye(3)
    if sl is not None:
        H[0:3, sl.start] = -(R_WV @ d_hat)
    if es is not None:
        H[0:3, es] = E  # its derivative (order 2) is not seen
    if ts is not None:
        H[0:2, ts.start:ts.start + 2] = np.eye(2)
    for blk in (ps, ws):  # psi (the first 3 of vo_scale_path), w
        if blk is not None:
            H[0:3, blk] = np.eye(3)
    H[3:6, th] = -R_VC.T
    if ds is not None:
        H[3:6, ds] = right_jacobian(a_C)
    return H


def _noise(R_WC: np.ndarray, opts: AnchoredPoseOptions, along_track: AlongTrack | None) -> np.ndarray:
    """White part: in C ``white_*``, plus, when the along-track error is white, that error along
    the horizontal velocity and its leak across the track."""
    R_p = R_WC @ np.diag(np.square(opts.white_p_C_m)) @ R_WC.T
    if along_track is not None:
        u = along_track.u
        c = np.array([-u[1], u[0], 0.0])
        g2 = (opts.track_white_m * min(1.0, along_track.speed_m_s / opts.track_ref_speed_m_s)) ** 2
        R_p = R_p + g2 * (np.outer(u, u) + along_track.var_angle * np.outer(c, c))
    R = np.zeros((6, 6))
    R[0:3, 0:3] = R_p
    R[3:6, 3:6] = np.diag(np.square(opts.white_theta_C_rad))
    return R


# ---------------------------------------------------------------- the same, compiled


def anchored_visual_pose_model_compiled(
    x: NominalState,
    aug_x: Mapping[str, np.ndarray],
    aug_slice: Callable[[str], slice],
    n_states: int,
    p_VC: np.ndarray,
    R_VC: np.ndarray,
    p_VC0: np.ndarray,
    T_BC: np.ndarray,
    opts: AnchoredPoseOptions,
    along_track: AlongTrack | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`anchored_visual_pose_model` by a numba kernel (the tests: the same to 1e-12); what
    the update runs per VO pose."""
    cols = _columns(aug_slice, aug_x, opts)
    t_W = np.array([aug_x["vo_track"][0], aug_x["vo_track"][1], 0.0]) if opts.track_state else np.zeros(3)
    noise = np.zeros(12)
    noise[0:3], noise[3:6] = np.square(opts.white_p_C_m), np.square(opts.white_theta_C_rad)
    if along_track is not None:
        g = opts.track_white_m * min(1.0, along_track.speed_m_s / opts.track_ref_speed_m_s)
        noise[6], noise[7], noise[8:11], noise[11] = g * g, along_track.var_angle, along_track.u, 1.0
    f = np.ascontiguousarray
    return _anchored_kernel(
        f(x.p_WB, float), f(x.q_WB, float), f(aug_x["theta_WV"], float), f(aug_x["p_WC0"], float),
        _scale(aug_x), _part(aug_x, "vo_slow", 3), _part(aug_x, "vo_drift_C", 3), t_W,
        _part(aug_x, "vo_scale_path", 3) + _part(aug_x, "vo_drift_W", 3), f(p_VC, float), f(R_VC, float), f(p_VC0, float),
        f(T_BC, float), cols, n_states, opts.slow_in_map, noise)


@njit(cache=True)
def _anchored_kernel(p_WB, q_WB, R_WV, p0, lam, e, a_C, t_W, psi, p_VC, R_VC, p_VC0, T_BC, cols, n, slow_in_map,
                     noise):
    """The residual, H and R of :func:`anchored_visual_pose_model`, written out. ``cols``: the
    first columns of theta_WV, p_WC0, lambda, vo_slow, vo_track, vo_scale_path, vo_drift_W,
    vo_drift_C (-1: absent); ``noise``: white_p^2 (3), white_theta^2 (3), the along-track g^2,
    its angle variance, u (3) and 1 when the white along-track term applies."""
    R_WB = so3.quat_to_rot(q_WB)
    R_BC, p_BC = T_BC[:3, :3].copy(), T_BC[:3, 3].copy()
    R_WC = so3.mat3(R_WB, R_BC)
    E = R_WV if slow_in_map else R_WC
    p_meas = p0 + lam * so3.vec3(R_WV, p_VC - p_VC0)
    p_pred = p_WB + so3.vec3(R_WB, p_BC) + so3.vec3(E, e) + t_W + psi
    exp_a = so3.so3_exp(a_C)
    r = np.empty(6)
    r[0:3] = p_meas - p_pred
    r[3:6] = so3.so3_log(so3.mat3(so3.mat3(R_WC, exp_a).T.copy(), so3.mat3(R_WV, R_VC)))
    H = np.zeros((6, n))
    lever = p_BC if slow_in_map else p_BC + so3.vec3(R_BC, e)
    H[0:3, 3:6] = -so3.mat3(R_WB, so3.skew(lever))  # the core's dtheta: Idx.theta, columns 3-5
    H[3:6, 3:6] = so3.mat3(exp_a.T.copy(), R_BC.T.copy())
    d_hat = so3.vec3(R_WV.T.copy(), p_pred - p0) / lam
    H[0:3, cols[0]:cols[0] + 3] = lam * so3.mat3(R_WV, so3.skew(d_hat - e / lam if slow_in_map else d_hat))
    if cols[2] >= 0:
        H[0:3, cols[2]] = -so3.vec3(R_WV, d_hat)
    if cols[3] >= 0:
        H[0:3, cols[3]:cols[3] + 3] = E
    H[3:6, cols[0]:cols[0] + 3] = -R_VC.T
    if cols[7] >= 0:
        H[3:6, cols[7]:cols[7] + 3] = so3.right_jacobian(a_C)
    for i in range(3):  # the core's dp (Idx.p: columns 0-2), -p_WC0 and the position errors psi, w
        H[i, i] = 1.0
        H[i, cols[1] + i] = -1.0
        for c in (cols[5], cols[6]):
            if c >= 0:
                H[i, c + i] = 1.0
    if cols[4] >= 0:
        H[0, cols[4]] = 1.0
        H[1, cols[4] + 1] = 1.0
    R = np.zeros((6, 6))
    u = noise[8:11]
    c = np.array([-u[1], u[0], 0.0])
    for i in range(3):
        for j in range(3):
            s = 0.0
            for k in range(3):
                s += R_WC[i, k] * noise[k] * R_WC[j, k]
            if noise[11] > 0.0:
                s += noise[6] * (u[i] * u[j] + noise[7] * c[i] * c[j])
            R[i, j] = s
        R[3 + i, 3 + i] = noise[3 + i]
    return r, H, R
