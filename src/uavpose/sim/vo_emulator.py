"""Monocular VO emulator and its error figures against truth (docs/design.md sections 3.4 and 12).

The VO reports the camera pose in V (the true camera frame at the VO's first frame) in VO units
(metres / λ). Errors (sized in :class:`~uavpose.sim.config.VoSimConfig`, reasons there):
- attitude: ``R_VC' = R_VC Exp(d_drift) Exp(d_white)``, both per camera axis (right perturbation);
- position: scale drift on each increment, ``p' = Σ exp(ℓ_k) Δp_k``; plus a small isotropic random
  walk in V; plus errors in C (``R_VC e_C``), largest along the optical axis: small white noise
  and a slow, smooth, bounded error (second-order Gauss-Markov in the distance travelled, its
  level fixed per flight). ``slow_error_frame`` "map": the slow error builds up in V instead,
  driven along the camera's axes of the moment, from typical draws (see VoSimConfig); plus an
  along-track error along the horizontal direction of travel, white per frame or, with
  ``pos_track_length_m`` > 0, smooth over that much forward travel and kept in V.
Position and attitude errors are independent (not coupled through the path), on purpose.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from ..dataset import Dataset, VoStream
from ..errors import ConfigError
from ..geometry import pose_inv, quats_to_rots_scipy, rots_to_quats_scipy, rots_to_rpy, wrap_angle
from .config import VoSimConfig
from .trajectory import Kinematics


def camera_poses_W(kin: Kinematics, T_BC: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """True ``R_WC`` (N, 3, 3) and ``p_WC`` (N, 3) of the camera at the instants of ``kin``."""
    R_WC = kin.R_WB @ T_BC[:3, :3]
    p_WC = kin.p_W + np.einsum("nij,j->ni", kin.R_WB, T_BC[:3, 3])
    return R_WC, p_WC


def _random_walk(n: int, dt_s: float, density: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    steps = np.asarray(density, dtype=float) * math.sqrt(dt_s) * rng.standard_normal((n, len(np.atleast_1d(density))))
    steps[0] = 0.0
    return np.cumsum(steps, axis=0)


def _path_grid(p: np.ndarray, length_m: float) -> tuple[np.ndarray, float, float, float]:
    """The distance travelled at each pose of ``p`` (N,), the step of the N-point grid evenly
    spaced along it, and the AR(2) pole ``r = exp(-step / length_m)`` and input gain ``b`` of a
    unit critically damped Gauss-Markov process on that grid (step 0: no travel)."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    step = s[-1] / (len(p) - 1) if len(p) > 1 else 0.0
    if length_m <= 0.0 or step <= 0.0:
        return s, 0.0, 0.0, 0.0
    r = math.exp(-step / length_m)
    return s, step, r, math.sqrt((1.0 - r * r) ** 3 / (1.0 + r * r))


def second_order_filter(b: float, r: float, w: np.ndarray) -> np.ndarray:
    """``scipy.signal.lfilter([b], [1, -2 r, r^2], w, axis=0)`` with its arithmetic (transposed
    direct form II), without importing scipy.signal (0.6 s): y[k] = b w[k] + (2 r y[k-1] - r^2 y[k-2])."""
    y = np.empty_like(w, dtype=float)
    z0, z1 = np.zeros(w.shape[1:]), np.zeros(w.shape[1:])
    a1, a2 = -2.0 * r, r * r
    for k in range(len(w)):
        y[k] = b * w[k] + z0
        z0 = (0.0 * w[k] - a1 * y[k]) + z1
        z1 = 0.0 * w[k] - a2 * y[k]
    return y


def slow_error_over_path(p: np.ndarray, sigma: np.ndarray, length_m: float, rng: np.random.Generator,
                         R_VC: np.ndarray | None = None) -> np.ndarray:
    """The slow error at each pose of the path ``p`` (N, 3): a second-order Gauss-Markov process
    in the distance travelled (correlation length ``length_m``), not in time. A VO drifts as it
    moves and holds still when the camera does (drift is quoted per metre of path, as KITTI's
    and TUM's RPE); a process in time would drift while hovering. Drawn on N points evenly
    spaced along the path (fixed shape: same seed, same bytes), read at each pose's distance.

    ``R_VC`` (N, 3, 3): the error builds up in V, driven along the camera's axes of the moment
    (``sigma`` per camera axis: the stationary level while the camera holds its attitude). The
    error already made stays in the map when the camera turns, as a VO's does; it does not swing
    round with the camera. None: the process per axis of ``p``'s frame."""
    s, step, r, b = _path_grid(p, length_m)
    n = len(p)
    sigma = np.asarray(sigma, dtype=float)
    w = rng.standard_normal((n, len(sigma)))
    if step <= 0.0 or not np.any(sigma):
        return np.zeros_like(w)
    s_grid = np.arange(n) * step
    w = w * sigma
    if R_VC is not None:
        near = np.clip(np.searchsorted(s, s_grid), 0, n - 1)
        w = np.einsum("nij,nj->ni", R_VC[near], w)
    w[0] = 0.0
    grid = second_order_filter(b, r, w)
    return np.column_stack([np.interp(s, s_grid, grid[:, j]) for j in range(grid.shape[1])])


def _fix_rms(x: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Scale each column of ``x`` so that its RMS over the rows is ``target`` (zero stays zero)."""
    rms = np.sqrt(np.mean(x * x, axis=0))
    gain = np.divide(np.asarray(target, dtype=float), rms, out=np.zeros_like(rms), where=rms > 0.0)
    return x * gain


def slow_error_ms_W(p: np.ndarray, R_VC: np.ndarray, R_WV: np.ndarray, sigma: np.ndarray, length_m: float) -> np.ndarray:
    """Expected mean square per axis of W, over the poses, of :func:`slow_error_over_path` on
    this path (no draw: its covariance carried along the same grid)."""
    s, step, r, b = _path_grid(p, length_m)
    n = len(p)
    if step <= 0.0 or not np.any(sigma):
        return np.zeros(3)
    near = np.clip(np.searchsorted(s, np.arange(n) * step), 0, n - 1)
    Q = np.einsum("nij,j,nkj->nik", R_VC[near], np.square(sigma), R_VC[near]) * b * b
    A = np.kron(np.array([[2.0 * r, -r * r], [1.0, 0.0]]), np.eye(3))  # [x_k, x_k-1]
    P = np.zeros((6, 6))
    var = np.zeros((n, 3, 3))
    for k in range(1, n):
        P = A @ P @ A.T
        P[:3, :3] += Q[k]
        var[k] = P[:3, :3]
    grid_ms = np.einsum("ij,njk,ik->ni", R_WV, var, R_WV)  # diag(R_WV var R_WV^T)
    at_pose = np.clip(np.round(s / step).astype(int), 0, n - 1)
    return grid_ms[at_pose].mean(axis=0)


def _horizontal_travel(v_W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The horizontal direction of travel (N, 3; zero while still) and speed (N,) of ``v_W``."""
    v_h = v_W.copy()
    v_h[:, 2] = 0.0
    speed = np.linalg.norm(v_h, axis=1)
    return np.divide(v_h, speed[:, None], out=np.zeros_like(v_h), where=speed[:, None] > 1e-6), speed


def _along_track_error(kin: Kinematics, R_WV: np.ndarray, cfg: VoSimConfig) -> np.ndarray:
    """Per-frame std (N, 3) of the white along-track error, in V: along the horizontal direction
    of travel, ``pos_track_white_m * min(1, |v_h| / track_ref_speed_m_s)``.

    A forward-moving monocular camera resolves its translation along the optical axis worst (the
    focus of expansion sits in the image, parallax vanishes there); that error grows with the
    forward motion per frame and is absent in the vertical take-off, whose motion is across the
    optical axis (large parallax)."""
    u, speed = _horizontal_travel(kin.v_W)
    gain = cfg.pos_track_white_m * np.minimum(1.0, speed / cfg.track_ref_speed_m_s)
    return (u * gain[:, None]) @ R_WV  # R_WV^T (u gain), row-wise


def along_track_markov(kin: Kinematics, R_WV: np.ndarray, cfg: VoSimConfig, rng: np.random.Generator) -> np.ndarray:
    """The along-track error in V (N, 3) when ``pos_track_length_m`` > 0: a second-order
    Gauss-Markov process in the HORIZONTAL distance travelled (correlation length
    ``pos_track_length_m``, stationary level ``pos_track_white_m``), driven along the horizontal
    direction of travel of the moment and kept in the map as the camera turns. It grows with
    forward travel only: still while hovering or climbing (the take-off's motion is across the
    optical axis). Smooth: a VO does not jump between frames 40 ms apart."""
    u, _ = _horizontal_travel(kin.v_W)
    c = np.column_stack([-u[:, 1], u[:, 0], np.zeros(len(u))])
    z = np.broadcast_to(np.array([0.0, 0.0, 1.0]), u.shape)
    R_V_drive = np.einsum("ji,njk->nik", R_WV, np.stack([u, c, z], axis=2))  # R_WV^T [u c z]
    p_h = kin.p_W.copy()
    p_h[:, 2] = 0.0
    sigma = np.array([cfg.pos_track_white_m, 0.0, 0.0])  # along u only
    return slow_error_over_path(p_h, sigma, cfg.pos_track_length_m, rng, R_V_drive)


def _typical_map_errors(p_VC: np.ndarray, R_VC: np.ndarray, R_WV: np.ndarray, n: int, dt: float, cfg: VoSimConfig,
                        sub: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """The ln(scale) walk and the slow error in V (``slow_error_frame`` "map"): drawn from ``sub``
    again until the flight's RMS of each (the slow error per axis of W, the walk) is within
    ``typical_tolerance`` of its expected value on this path, the closest of
    ``typical_max_draws`` otherwise (``typical_flight``; False: one free draw)."""
    sigma = np.asarray(cfg.pos_slow_map_C_m, dtype=float)
    want = np.concatenate([np.sqrt(slow_error_ms_W(p_VC, R_VC, R_WV, sigma, cfg.pos_slow_length_m)),
                           [cfg.log_scale_drift_sqrt_s * math.sqrt((n - 1) * dt / 2.0)]])  # the walk's expected RMS
    best = None
    for _ in range(cfg.typical_max_draws if cfg.typical_flight else 1):
        log_scale = _random_walk(n, dt, np.array([cfg.log_scale_drift_sqrt_s]), sub)[:, 0]
        slow_V = slow_error_over_path(p_VC, sigma, cfg.pos_slow_length_m, sub, R_VC)
        got = np.concatenate([np.sqrt(np.mean((slow_V @ R_WV.T) ** 2, axis=0)), [np.sqrt(np.mean(log_scale**2))]])
        off = float(np.max(np.abs(np.divide(got, want, out=np.ones_like(got), where=want > 0.0) - 1.0)))
        if best is None or off < best[0]:
            best = (off, log_scale, slow_V)
        if off <= cfg.typical_tolerance:
            break
    return best[1], best[2]


def simulate_vo(kin: Kinematics, cfg: VoSimConfig, T_BC: np.ndarray, rng: np.random.Generator) -> tuple[VoStream, np.ndarray]:
    """VO poses at the instants of ``kin`` (its first instant defines V). Returns the stream and
    the true ``T_WV`` (4x4). All draws have fixed shapes (same seed, same bytes)."""
    n = len(kin.t_s)
    dt = 1.0 / cfg.rate_hz
    R_WC, p_WC = camera_poses_W(kin, T_BC)
    R_WV, p_WV = R_WC[0], p_WC[0]
    R_VC = np.einsum("ji,njk->nik", R_WV, R_WC)
    p_VC = (p_WC - p_WV) @ R_WV  # R_WVᵀ (p_WC − p_WV), row-wise

    att_drift = _random_walk(n, dt, np.radians(cfg.att_drift_C_deg_sqrt_s), rng)
    att_white = np.radians(cfg.att_white_C_deg) * rng.standard_normal((n, 3))
    if cfg.slow_error_frame == "map":
        log_scale, pos_slow_V = _typical_map_errors(p_VC, R_VC, R_WV, n, dt, cfg, np.random.default_rng(rng.integers(2**63)))
        pos_drift = _random_walk(n, dt, np.full(3, cfg.pos_drift_V_m_sqrt_s), rng)
    elif cfg.slow_error_frame == "camera":
        log_scale = _random_walk(n, dt, np.array([cfg.log_scale_drift_sqrt_s]), rng)[:, 0]
        pos_drift = _random_walk(n, dt, np.full(3, cfg.pos_drift_V_m_sqrt_s), rng)
        pos_slow_C = slow_error_over_path(p_VC, np.asarray(cfg.pos_slow_C_m), cfg.pos_slow_length_m, rng)
        if cfg.per_flight_rms:  # the flight's own error level is the configured one; only its shape is random
            pos_slow_C = _fix_rms(pos_slow_C, np.asarray(cfg.pos_slow_C_m))
            span_s = (n - 1) * dt
            log_scale = _fix_rms(log_scale[:, None], np.array([cfg.log_scale_drift_sqrt_s * math.sqrt(span_s / 2.0)]))[:, 0]
        pos_slow_V = np.einsum("nij,nj->ni", R_VC, pos_slow_C)
    else:
        raise ConfigError(f"sim.vo.slow_error_frame: expected 'camera' or 'map', got {cfg.slow_error_frame!r}")
    pos_white_C = np.asarray(cfg.pos_white_C_m) * rng.standard_normal((n, 3))
    if cfg.pos_track_length_m > 0.0:
        pos_track_V = along_track_markov(kin, R_WV, cfg, np.random.default_rng(rng.integers(2**63)))
    else:
        pos_track_V = _along_track_error(kin, R_WV, cfg) * rng.standard_normal(n)[:, None]
    # V is the camera frame of the first pose: that pose is exact (ORB-SLAM outputs the identity).
    att_white[0] = 0.0
    pos_white_C[0] = 0.0
    pos_track_V[0] = 0.0

    R_err = Rotation.from_rotvec(att_drift) * Rotation.from_rotvec(att_white)
    R_VC_meas = R_VC @ R_err.as_matrix()
    increments = np.diff(p_VC, axis=0, prepend=p_VC[:1])
    p_scaled = np.cumsum(np.exp(log_scale)[:, None] * increments, axis=0) + p_VC[0]
    p_meas = p_scaled + pos_drift + pos_track_V + pos_slow_V + np.einsum("nij,nj->ni", R_VC, pos_white_C)

    stream = VoStream(
        t_s=kin.t_s - cfg.time_offset_s,  # the camera's clock (docs/design.md 3.9)
        p_VC=p_meas / cfg.scale_truth,
        q_VC=rots_to_quats_scipy(R_VC_meas),
        segment=np.zeros(n, dtype=int),
        t_arrival_s=kin.t_s + cfg.latency_s,
    )
    T_WV = np.eye(4)
    T_WV[:3, :3], T_WV[:3, 3] = R_WV, p_WV
    return stream, T_WV


def vo_body_poses_W(dataset: Dataset) -> tuple[np.ndarray, np.ndarray]:
    """The VO's body pose in W with the TRUE scale and ``T_WV`` (``meta``): ``R_WB`` (N, 3, 3),
    ``p_WB`` (N, 3), via ``T_WB = T_WV S(λ) T_VC T_BC⁻¹`` (docs/design.md 3.4)."""
    lam = float(dataset.meta["scale_truth"])
    T_WV = np.asarray(dataset.meta["T_WV_truth"], dtype=float)
    T_CB = pose_inv(np.asarray(dataset.calib.T_BC, dtype=float))
    R_VC = quats_to_rots_scipy(dataset.vo.q_VC)
    R_WC = T_WV[:3, :3] @ R_VC
    p_WC = (lam * dataset.vo.p_VC) @ T_WV[:3, :3].T + T_WV[:3, 3]
    R_WB = R_WC @ T_CB[:3, :3]
    p_WB = p_WC + np.einsum("nij,j->ni", R_WC, T_CB[:3, 3])
    return R_WB, p_WB


def vo_alone_rmse(dataset: Dataset) -> dict[str, float]:
    """Per-axis RMSE of VO alone (true λ and T_WV) against truth over the flight after take-off
    (``meta['phases']['flight']``): keys x_m, y_m, z_m, roll_deg, pitch_deg, yaw_deg. Attitude
    errors are wrapped differences of ZYX Euler angles of the body (as the paper's Table 2)."""
    t0, t1 = dataset.meta["phases"]["flight"]
    R_WB, p_WB = vo_body_poses_W(dataset)
    t_vo = dataset.vo.t_s + float(dataset.meta.get("vo_time_offset_s", 0.0))  # the images' IMU times
    keep = (t_vo >= t0) & (t_vo <= t1)
    idx = np.searchsorted(dataset.truth.t_s, t_vo[keep])
    idx = np.clip(idx, 0, len(dataset.truth.t_s) - 1)
    p_err = p_WB[keep] - dataset.truth.p_WB[idx]
    rpy_true = rots_to_rpy(quats_to_rots_scipy(dataset.truth.q_WB[idx]))
    rpy_err = wrap_angle(rots_to_rpy(R_WB[keep]) - rpy_true)
    rms_p = np.sqrt(np.mean(p_err**2, axis=0))
    rms_a = np.degrees(np.sqrt(np.mean(rpy_err**2, axis=0)))
    return {
        "x_m": float(rms_p[0]),
        "y_m": float(rms_p[1]),
        "z_m": float(rms_p[2]),
        "roll_deg": float(rms_a[0]),
        "pitch_deg": float(rms_a[1]),
        "yaw_deg": float(rms_a[2]),
    }
