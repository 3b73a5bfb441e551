"""Local bundle adjustment (ORB-SLAM's LocalBundleAdjustment) with scipy.optimize.least_squares.

Unknowns: the free keyframe poses (rotation increment phi with R = Exp(phi) R0, and t_CW) and the
points. Residuals: reprojection errors in ideal pixels divided by the keypoint's level sigma,
Huber loss. The Jacobian is analytic and sparse (each residual pair touches one pose and one
point); ``jacobian_sparsity`` gives the same structure for finite-difference checks.
Two solvers of the same problem: ``solve`` (least_squares, trust region + LSMR) and
``solve_schur`` (Levenberg-Marquardt with the points eliminated, the default: about 10x faster at
equal accuracy, see tests/vo/test_ba.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix, csr_matrix, diags

from ..geometry import right_jacobian, so3_exp
from .geom import skew_batch


@dataclass
class BaProblem:
    T_CW: np.ndarray  # (n_cams,4,4)
    fixed: np.ndarray  # (n_cams,) bool
    p_W: np.ndarray  # (n_pts,3)
    cam: np.ndarray  # (n_obs,) camera index of each observation
    pt: np.ndarray  # (n_obs,) point index
    xy: np.ndarray  # (n_obs,2) ideal pixels
    inv_sigma: np.ndarray  # (n_obs,) 1/sigma [1/px]
    K: np.ndarray

    def free_index(self) -> np.ndarray:
        """Position of each camera among the free ones (-1 when fixed)."""
        idx = np.full(len(self.fixed), -1)
        idx[~self.fixed] = np.arange(int((~self.fixed).sum()))
        return idx


def _unpack(prob: BaProblem, x: np.ndarray):
    nf = int((~prob.fixed).sum())
    cam_x = x[: 6 * nf].reshape(nf, 6)
    pts = x[6 * nf:].reshape(-1, 3)
    R = prob.T_CW[:, :3, :3].copy()
    t = prob.T_CW[:, :3, 3].copy()
    free = np.flatnonzero(~prob.fixed)
    for k, c in enumerate(free):
        R[c] = so3_exp(cam_x[k, :3]) @ prob.T_CW[c, :3, :3]
        t[c] = cam_x[k, 3:]
    return R, t, pts, cam_x


def residuals(x: np.ndarray, prob: BaProblem) -> np.ndarray:
    R, t, pts, _ = _unpack(prob, x)
    p_C = np.einsum("nij,nj->ni", R[prob.cam], pts[prob.pt]) + t[prob.cam]
    z = np.where(np.abs(p_C[:, 2]) < 1e-6, 1e-6, p_C[:, 2])
    K = prob.K
    u = K[0, 0] * p_C[:, 0] / z + K[0, 2]
    v = K[1, 1] * p_C[:, 1] / z + K[1, 2]
    return (np.column_stack([u, v]) - prob.xy).__mul__(prob.inv_sigma[:, None]).ravel()


def jacobian(x: np.ndarray, prob: BaProblem) -> csr_matrix:
    R, t, pts, cam_x = _unpack(prob, x)
    n = len(prob.cam)
    q_C = np.einsum("nij,nj->ni", R[prob.cam], pts[prob.pt])
    p_C = q_C + t[prob.cam]
    z = np.where(np.abs(p_C[:, 2]) < 1e-6, 1e-6, p_C[:, 2])
    fx, fy = prob.K[0, 0], prob.K[1, 1]
    Jp = np.zeros((n, 2, 3))
    Jp[:, 0, 0] = fx / z
    Jp[:, 0, 2] = -fx * p_C[:, 0] / z**2
    Jp[:, 1, 1] = fy / z
    Jp[:, 1, 2] = -fy * p_C[:, 1] / z**2
    Jp *= prob.inv_sigma[:, None, None]
    Jl = np.stack([right_jacobian(-c[:3]) for c in cam_x]) if len(cam_x) else np.zeros((0, 3, 3))
    fidx = prob.free_index()[prob.cam]
    nf = len(cam_x)
    rows = np.arange(2 * n).reshape(n, 2)
    r_list, c_list, v_list = [], [], []
    # points
    Jpt = Jp @ R[prob.cam]
    r_list.append(np.repeat(rows, 3, axis=1).ravel())
    c_list.append(np.tile((6 * nf + 3 * prob.pt[:, None] + np.arange(3)[None, :]), (1, 2)).reshape(n, 2, 3).ravel())
    v_list.append(Jpt.ravel())
    # free poses
    f = fidx >= 0
    if f.any():
        Jphi = -Jp[f] @ skew_batch(q_C[f]) @ Jl[fidx[f]]
        Jt = Jp[f]
        Jc = np.concatenate([Jphi, Jt], axis=2)  # (nf_obs,2,6)
        r_list.append(np.repeat(rows[f], 6, axis=1).ravel())
        cols = 6 * fidx[f][:, None] + np.arange(6)[None, :]
        c_list.append(np.tile(cols, (1, 2)).reshape(-1, 2, 6).ravel())
        v_list.append(Jc.ravel())
    shape = (2 * n, 6 * nf + 3 * len(pts))
    return coo_matrix((np.concatenate(v_list), (np.concatenate(r_list), np.concatenate(c_list))), shape=shape).tocsr()


def jacobian_sparsity(prob: BaProblem) -> csr_matrix:
    """The 0/1 structure of the Jacobian (for least_squares' finite differences)."""
    x0 = initial_vector(prob)
    j = jacobian(x0, prob)
    j.data[:] = 1.0
    return j


def initial_vector(prob: BaProblem) -> np.ndarray:
    free = np.flatnonzero(~prob.fixed)
    cams = np.zeros((len(free), 6))
    cams[:, 3:] = prob.T_CW[free, :3, 3]
    return np.concatenate([cams.ravel(), prob.p_W.ravel()])


def solve(prob: BaProblem, huber: float, max_nfev: int, lsmr_maxiter: int = 40) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the BA; returns (T_CW of all cameras, points, per-observation chi2 after BA)."""
    x0 = initial_vector(prob)
    res = least_squares(residuals, x0, jac=jacobian, args=(prob,), loss="huber", f_scale=huber,
                        max_nfev=max_nfev, method="trf", tr_solver="lsmr", x_scale="jac",
                        tr_options={"maxiter": lsmr_maxiter})
    R, t, pts, _ = _unpack(prob, res.x)
    T = prob.T_CW.copy()
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    r = residuals(res.x, prob).reshape(-1, 2)
    return T, pts, np.sum(r * r, axis=1)


def _huber_weights(r: np.ndarray, huber: float) -> np.ndarray:
    """IRLS weight per observation (both residuals of a pair share it) for the Huber loss."""
    e = np.sqrt(np.sum(r.reshape(-1, 2) ** 2, axis=1))
    return np.where(e <= huber, 1.0, huber / np.maximum(e, 1e-300))


def _robust_cost(r: np.ndarray, huber: float) -> float:
    e2 = np.sum(r.reshape(-1, 2) ** 2, axis=1)
    e = np.sqrt(e2)
    return float(np.where(e <= huber, e2, 2 * huber * e - huber**2).sum())


def solve_schur(prob: BaProblem, huber: float, max_iterations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same problem by Levenberg-Marquardt on the normal equations with the points eliminated
    (Schur complement, as g2o does for ORB-SLAM), Huber by IRLS. Much faster than the generic
    trust-region solver; ``solve`` is its oracle in the tests. Returns like ``solve``."""

    x = initial_vector(prob)
    nc = 6 * int((~prob.fixed).sum())
    r = residuals(x, prob)
    cost = _robust_cost(r, huber)
    lam = 1e-4
    for _ in range(max_iterations):
        J = jacobian(x, prob)
        w = np.repeat(_huber_weights(r, huber), 2)
        JtW = (J.T @ diags(w)).tocsr()
        H = (JtW @ J).tocsr()
        g = JtW @ r
        improved = False
        for _ in range(6):
            Hd = H + diags(lam * H.diagonal() + 1e-12)
            Hpp = Hd[:nc, :nc].toarray()
            Hpl = Hd[:nc, nc:]
            n_pts = (H.shape[0] - nc) // 3
            try:
                inv3 = np.linalg.inv(_block_diag3(Hd[nc:, nc:], n_pts))
            except np.linalg.LinAlgError:
                lam *= 10
                continue
            Hll_inv = _sparse_block3(inv3)
            gp, gl = g[:nc], g[nc:]
            if nc:
                S = Hpp - (Hpl @ Hll_inv @ Hpl.T).toarray()
                rhs = -(gp - Hpl @ (Hll_inv @ gl))
                try:
                    dp = np.linalg.solve(S, rhs)
                except np.linalg.LinAlgError:
                    lam *= 10
                    continue
                dl = Hll_inv @ (-gl - Hpl.T @ dp)
            else:
                dp = np.zeros(0)
                dl = Hll_inv @ (-gl)
            x_new = x + np.concatenate([dp, dl])
            r_new = residuals(x_new, prob)
            cost_new = _robust_cost(r_new, huber)
            if cost_new < cost:
                small = cost - cost_new < 1e-4 * cost
                x, r, cost = x_new, r_new, cost_new
                lam = max(lam / 3, 1e-7)
                improved = True
                break
            lam *= 10
        if not improved or small:
            break
    R, t, pts, _ = _unpack(prob, x)
    T = prob.T_CW.copy()
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    rr = r.reshape(-1, 2)
    return T, pts, np.sum(rr * rr, axis=1)


def _block_diag3(Hll: csr_matrix, n: int) -> np.ndarray:
    """The 3x3 diagonal blocks of a block-diagonal sparse matrix, (n,3,3)."""
    coo = Hll.tocoo()
    out = np.zeros((n, 3, 3))
    same = (coo.row // 3) == (coo.col // 3)
    out[coo.row[same] // 3, coo.row[same] % 3, coo.col[same] % 3] = coo.data[same]
    return out


def _sparse_block3(b: np.ndarray) -> csr_matrix:
    n = len(b)
    rows = (3 * np.arange(n)[:, None, None] + np.arange(3)[None, :, None]).repeat(3, axis=2)
    cols = (3 * np.arange(n)[:, None, None] + np.arange(3)[None, None, :]).repeat(3, axis=1)
    return coo_matrix((b.ravel(), (rows.ravel(), cols.ravel())), shape=(3 * n, 3 * n)).tocsr()
