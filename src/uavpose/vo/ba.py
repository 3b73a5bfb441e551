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
from scipy.sparse import coo_matrix, csr_matrix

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


def jacobian_blocks(x: np.ndarray, prob: BaProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The non-zero blocks of the Jacobian of ``residuals``: d r / d point (n_obs,2,3), d r / d
    [phi, t] of the observation's camera (n_obs,2,6; zero where the camera is fixed) and the
    camera's position among the free ones (n_obs,; -1 when fixed)."""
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
    Jpt = Jp @ R[prob.cam]
    Jc = np.zeros((n, 2, 6))
    f = fidx >= 0
    if f.any():
        Jc[f, :, :3] = -Jp[f] @ skew_batch(q_C[f]) @ Jl[fidx[f]]
        Jc[f, :, 3:] = Jp[f]
    return Jpt, Jc, fidx


def jacobian(x: np.ndarray, prob: BaProblem) -> csr_matrix:
    """The Jacobian of ``residuals`` as a sparse matrix (the blocks of ``jacobian_blocks``)."""
    Jpt, Jc, fidx = jacobian_blocks(x, prob)
    n = len(prob.cam)
    nf = int((~prob.fixed).sum())
    rows = np.arange(2 * n).reshape(n, 2)
    r_list = [np.repeat(rows, 3, axis=1).ravel()]
    c_list = [np.tile((6 * nf + 3 * prob.pt[:, None] + np.arange(3)[None, :]), (1, 2)).reshape(n, 2, 3).ravel()]
    v_list = [Jpt.ravel()]
    f = fidx >= 0
    if f.any():
        r_list.append(np.repeat(rows[f], 6, axis=1).ravel())
        cols = 6 * fidx[f][:, None] + np.arange(6)[None, :]
        c_list.append(np.tile(cols, (1, 2)).reshape(-1, 2, 6).ravel())
        v_list.append(Jc[f].ravel())
    shape = (2 * n, 6 * nf + 3 * len(prob.p_W))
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
    T, pts = _poses_and_points(prob, res.x)
    r = residuals(res.x, prob).reshape(-1, 2)
    return T, pts, np.sum(r * r, axis=1)


def _poses_and_points(prob: BaProblem, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``T_CW`` of all cameras (the fixed ones unchanged) and the points of the vector ``x``."""
    R, t, pts, _ = _unpack(prob, x)
    T = prob.T_CW.copy()
    T[:, :3, :3] = R
    T[:, :3, 3] = t
    return T, pts


def huber_weights(r: np.ndarray, huber: float) -> np.ndarray:
    """IRLS weight per observation (both residuals of a pair share it) for the Huber loss."""
    e = np.sqrt(np.sum(r.reshape(-1, 2) ** 2, axis=1))
    return np.where(e <= huber, 1.0, huber / np.maximum(e, 1e-300))


def robust_cost(r: np.ndarray, huber: float) -> float:
    """Huber cost of the residual pairs (2 per observation): ``e^2`` up to ``huber``, then linear."""
    e2 = np.sum(r.reshape(-1, 2) ** 2, axis=1)
    e = np.sqrt(e2)
    return float(np.where(e <= huber, e2, 2 * huber * e - huber**2).sum())


def solve_schur(prob: BaProblem, huber: float, max_iterations: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same problem by Levenberg-Marquardt on the normal equations with the points eliminated
    (Schur complement, as g2o does for ORB-SLAM), Huber by IRLS. Much faster than the generic
    trust-region solver; ``solve`` is its oracle in the tests. Returns like ``solve``.

    The normal equations are kept as blocks, not as a sparse matrix: H_pp is block diagonal (6x6
    per free camera, each observation touches one camera), H_ll block diagonal (3x3 per point),
    H_pl dense (6 n_free x 3 n_points; a window's cameras see most of its points)."""
    x = initial_vector(prob)
    nf = int((~prob.fixed).sum())
    r = residuals(x, prob)
    cost = robust_cost(r, huber)
    lam = 1e-4
    groups = normal_groups(prob, nf)
    for _ in range(max_iterations):
        blocks = normal_blocks(x, prob, r, huber_weights(r, huber), groups)
        improved = False
        for _ in range(6):
            dx = damped_step(*blocks, lam)
            if dx is None:  # singular at this damping
                lam *= 10
                continue
            x_new = x + dx
            r_new = residuals(x_new, prob)
            cost_new = robust_cost(r_new, huber)
            if cost_new < cost:
                small = cost - cost_new < 1e-4 * cost
                x, r, cost = x_new, r_new, cost_new
                lam = max(lam / 3, 1e-7)
                improved = True
                break
            lam *= 10
        if not improved or small:
            break
    T, pts = _poses_and_points(prob, x)
    rr = r.reshape(-1, 2)
    return T, pts, np.sum(rr * rr, axis=1)


def damped_step(Hpp: np.ndarray, Hll: np.ndarray, Hpl: np.ndarray, gp: np.ndarray, gl: np.ndarray,
                lam: float) -> np.ndarray | None:
    """The Levenberg-Marquardt step ``[dp, dl]`` of the blocks of :func:`normal_blocks`, damped by
    ``lam`` times each diagonal, the points eliminated (Schur complement); None when singular."""
    nf, n_pts = len(Hpp), len(Hll)
    dpp = Hpp[:, np.arange(6), np.arange(6)].copy()  # (nf,6) diagonal, for the damping
    dll = Hll[:, np.arange(3), np.arange(3)].copy()  # (n_pts,3)
    Hll_d = Hll.copy()
    Hll_d[:, np.arange(3), np.arange(3)] += lam * dll + 1e-12
    try:
        Hll_inv = np.linalg.inv(Hll_d)
    except np.linalg.LinAlgError:
        return None
    if nf:
        # Y = H_pl H_ll^-1, S = H_pp - Y H_pl^T
        Y = (Hpl.reshape(6 * nf, n_pts, 3).transpose(1, 0, 2) @ Hll_inv).transpose(1, 0, 2).reshape(6 * nf, -1)
        S = -(Y @ Hpl.T)
        for c in range(nf):
            S[6 * c:6 * c + 6, 6 * c:6 * c + 6] += Hpp[c] + np.diag(lam * dpp[c] + 1e-12)
        rhs = -(gp - Y @ gl)
        try:
            dp = np.linalg.solve(S, rhs)
        except np.linalg.LinAlgError:
            return None
        b = -gl - Hpl.T @ dp
    else:
        dp = np.zeros(0)
        b = -gl
    dl = (Hll_inv @ b.reshape(n_pts, 3, 1)).ravel()
    return np.concatenate([dp, dl])


class _GroupSum:
    """``sum(vals)[k] = sum of vals[i] with key[i] == k`` for k < n, vals (m, ...) -> (n, ...); the
    sort is done once per BA since the keys (observation -> point, camera) do not change.
    (``np.add.at`` was most of the BA time.)"""

    def __init__(self, key: np.ndarray, n: int) -> None:
        self.order = np.argsort(key, kind="stable")
        k = key[self.order]
        self.starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]]) if len(k) else np.zeros(0, int)
        self.groups = k[self.starts]
        self.n = n

    def sum(self, vals: np.ndarray) -> np.ndarray:
        out = np.zeros((self.n,) + vals.shape[1:])
        if len(self.starts):
            out[self.groups] = np.add.reduceat(vals[self.order], self.starts, axis=0)
        return out


def normal_groups(prob: BaProblem, nf: int) -> tuple[np.ndarray, _GroupSum, _GroupSum, _GroupSum]:
    """(free observations, sums by point, by free camera, by (free camera, point)) for ``normal_blocks``."""
    n_pts = len(prob.p_W)
    fidx = prob.free_index()[prob.cam]
    f = np.flatnonzero(fidx >= 0)
    return f, _GroupSum(prob.pt, n_pts), _GroupSum(fidx[f], nf), _GroupSum(fidx[f] * n_pts + prob.pt[f], nf * n_pts)


def normal_blocks(x: np.ndarray, prob: BaProblem, r: np.ndarray, w: np.ndarray, groups) -> tuple:
    """Blocks of J^T W J and J^T W r: H_pp (nf,6,6), H_ll (n_pts,3,3), H_pl (6 nf, 3 n_pts) dense,
    g_p (6 nf,), g_l (3 n_pts,). ``w`` is the IRLS weight per observation; ``groups`` from
    ``normal_groups``."""
    f, by_pt, by_cam, by_pair = groups
    nf, n_pts = by_cam.n, by_pt.n
    Jpt, Jc, _ = jacobian_blocks(x, prob)
    r2 = r.reshape(-1, 1, 2)
    WJpt = Jpt * w[:, None, None]
    Hll = by_pt.sum(WJpt.transpose(0, 2, 1) @ Jpt)
    gl = by_pt.sum((r2 @ WJpt)[:, 0])
    WJc = Jc[f] * w[f, None, None]
    WJcT = WJc.transpose(0, 2, 1)
    Hpp = by_cam.sum(WJcT @ Jc[f])
    gp = by_cam.sum((r2[f] @ WJc)[:, 0])
    Hpl = by_pair.sum(WJcT @ Jpt[f]).reshape(nf, n_pts, 6, 3).transpose(0, 2, 1, 3).reshape(6 * nf, 3 * n_pts)
    return Hpp, Hll, Hpl, gp.ravel(), gl.ravel()
