"""Small multi-view geometry for the VO: projection, triangulation, parallax, motion-only pose
optimisation (ORB-SLAM's PoseOptimization: Huber IRLS with chi-square outlier rounds).

Poses here are ``T_CW``: world (V) to camera, so ``p_C = R_CW p_W + t_CW``. Pixels are ideal
(undistorted) pixels with the pinhole K. Everything is vectorised numpy.
"""

from __future__ import annotations

import numpy as np

from ..geometry import so3_exp, skew

CHI2_2DOF = 5.991  # 95 % quantile, 2 degrees of freedom (ORB-SLAM's reprojection gate)
CHI2_1DOF = 3.841


def transform(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to points (N,3)."""
    return p @ T[:3, :3].T + T[:3, 3]


def project_K(K: np.ndarray, p_C: np.ndarray) -> np.ndarray:
    """Pinhole projection of camera points (N,3) to ideal pixels (N,2)."""
    z = p_C[:, 2]
    return np.column_stack([K[0, 0] * p_C[:, 0] / z + K[0, 2], K[1, 1] * p_C[:, 1] / z + K[1, 2]])


def triangulate(T1_CW: np.ndarray, T2_CW: np.ndarray, K: np.ndarray, xy1: np.ndarray, xy2: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of matched ideal pixels; returns points in W (N,3)."""
    P1 = K @ T1_CW[:3, :]
    P2 = K @ T2_CW[:3, :]
    A = np.empty((len(xy1), 4, 4))
    A[:, 0] = xy1[:, :1] * P1[2] - P1[0]
    A[:, 1] = xy1[:, 1:2] * P1[2] - P1[1]
    A[:, 2] = xy2[:, :1] * P2[2] - P2[0]
    A[:, 3] = xy2[:, 1:2] * P2[2] - P2[1]
    _, _, vt = np.linalg.svd(A)
    X = vt[:, -1, :]
    w = X[:, 3:4]
    w = np.where(np.abs(w) < 1e-12, 1e-12, w)
    return X[:, :3] / w


def parallax_cos(p_W: np.ndarray, c1_W: np.ndarray, c2_W: np.ndarray) -> np.ndarray:
    """Cosine of the angle between the rays from two camera centres to each point."""
    a = p_W - c1_W
    b = p_W - c2_W
    return np.sum(a * b, axis=1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)


def camera_centre(T_CW: np.ndarray) -> np.ndarray:
    return -T_CW[:3, :3].T @ T_CW[:3, 3]


def se3_left_update(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``Exp(xi) T`` with xi = [rho, phi] (translation then rotation), first-order translation part."""
    out = np.eye(4)
    dR = so3_exp(xi[3:])
    out[:3, :3] = dR @ T[:3, :3]
    out[:3, 3] = dR @ T[:3, 3] + xi[:3]
    return out


def reprojection_chi2(T_CW: np.ndarray, K: np.ndarray, p_W: np.ndarray, xy: np.ndarray, inv_sigma2: np.ndarray) -> np.ndarray:
    p_C = transform(T_CW, p_W)
    bad = p_C[:, 2] <= 1e-9
    p_C[bad, 2] = 1e-9
    e = project_K(K, p_C) - xy
    chi2 = np.sum(e * e, axis=1) * inv_sigma2
    chi2[bad] = np.inf
    return chi2


def _pose_step(T: np.ndarray, K: np.ndarray, p_W: np.ndarray, xy: np.ndarray, w: np.ndarray, huber2: float) -> np.ndarray:
    """One Huber-weighted Gauss-Newton step of ``optimize_pose`` (left perturbation [rho, phi]).

    The 2x6 Jacobian d(pixel)/d[rho, phi] = Jp [I, -[p_C]x] is written out per column, and H, g
    are summed as plain matrix products: einsum over (n,2,6) was a third of the pose time."""
    p_C = transform(T, p_W)
    x, y = p_C[:, 0], p_C[:, 1]
    iz = 1.0 / np.maximum(p_C[:, 2], 1e-6)
    fx, fy = K[0, 0], K[1, 1]
    u, v = x * iz, y * iz  # normalised coordinates
    e = np.empty((len(iz), 2))
    e[:, 0] = fx * u + K[0, 2] - xy[:, 0]
    e[:, 1] = fy * v + K[1, 2] - xy[:, 1]
    chi2 = np.sum(e * e, axis=1) * w
    rw = np.where(chi2 <= huber2, 1.0, np.sqrt(huber2 / np.maximum(chi2, 1e-300))) * w
    J = np.zeros((len(iz), 2, 6))
    J[:, 0, 0] = fx * iz
    J[:, 0, 2] = -fx * u * iz
    J[:, 0, 3] = -fx * u * v
    J[:, 0, 4] = fx * (1.0 + u * u)
    J[:, 0, 5] = -fx * v
    J[:, 1, 1] = fy * iz
    J[:, 1, 2] = -fy * v * iz
    J[:, 1, 3] = -fy * (1.0 + v * v)
    J[:, 1, 4] = fy * u * v
    J[:, 1, 5] = fy * u
    Jf = J.reshape(-1, 6)
    rw2 = np.repeat(rw, 2)
    Jw = Jf * rw2[:, None]
    H = Jw.T @ Jf
    g = Jw.T @ e.reshape(-1)
    return -np.linalg.solve(H + 1e-9 * np.eye(6), g)


def skew_batch(a: np.ndarray) -> np.ndarray:
    s = np.zeros((len(a), 3, 3))
    s[:, 0, 1], s[:, 0, 2] = -a[:, 2], a[:, 1]
    s[:, 1, 0], s[:, 1, 2] = a[:, 2], -a[:, 0]
    s[:, 2, 0], s[:, 2, 1] = -a[:, 1], a[:, 0]
    return s


def optimize_pose(T_CW: np.ndarray, K: np.ndarray, p_W: np.ndarray, xy: np.ndarray, inv_sigma2: np.ndarray,
                  rounds: int = 4, iterations: int = 10) -> tuple[np.ndarray, np.ndarray]:
    """Motion-only BA: Huber Gauss-Newton in rounds; after each round matches with chi2 > 5.991 are
    outliers for the next (ORB-SLAM Optimizer::PoseOptimization). Returns (T_CW, inlier mask)."""
    T = T_CW.copy()
    inl = np.ones(len(p_W), bool)
    if len(p_W) < 6:
        return T, np.zeros(len(p_W), bool)
    for r in range(rounds):
        if inl.sum() < 6:
            break
        p_in, xy_in, w_in = p_W[inl], xy[inl], inv_sigma2[inl]
        for _ in range(iterations):
            dx = _pose_step(T, K, p_in, xy_in, w_in, CHI2_2DOF if r < rounds - 1 else 1e18)
            T = se3_left_update(T, dx)
            if np.abs(dx).max() < 1e-7:
                break
        inl = reprojection_chi2(T, K, p_W, xy, inv_sigma2) <= CHI2_2DOF
    return T, inl


__all__ = ["transform", "project_K", "triangulate", "parallax_cos", "camera_centre", "optimize_pose",
           "reprojection_chi2", "se3_left_update", "skew", "CHI2_2DOF", "CHI2_1DOF"]
