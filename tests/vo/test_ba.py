"""Local bundle adjustment: analytic Jacobian, both solvers (vo/ba.py)."""

import numpy as np
import pytest

from uavpose.geometry import so3_exp
from uavpose.vo import ba

K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def _problem(seed=0, n_cams=5, n_pts=300, outliers=20):
    rng = np.random.default_rng(seed)
    P = rng.uniform([-3, -2, 4], [3, 2, 8], (n_pts, 3))
    T = np.stack([np.eye(4)] * n_cams)
    for c in range(n_cams):
        T[c, :3, :3] = so3_exp(rng.normal(0, 0.05, 3))
        T[c, :3, 3] = [-0.3 * c, 0.02 * c, 0.0]
    cam = np.repeat(np.arange(n_cams), n_pts)
    pt = np.tile(np.arange(n_pts), n_cams)
    p_C = np.einsum("nij,nj->ni", T[cam, :3, :3], P[pt]) + T[cam, :3, 3]
    xy = K[:2, :2] @ (p_C[:, :2] / p_C[:, 2:]).T
    xy = xy.T + K[:2, 2] + rng.normal(0, 0.5, (len(cam), 2))
    xy[:outliers] += 25.0
    fixed = np.zeros(n_cams, bool)
    fixed[:2] = True
    T0 = T.copy()
    for c in range(2, n_cams):
        T0[c, :3, :3] = so3_exp(rng.normal(0, 0.01, 3)) @ T[c, :3, :3]
        T0[c, :3, 3] += rng.normal(0, 0.03, 3)
    prob = ba.BaProblem(T0, fixed, P + rng.normal(0, 0.05, P.shape), cam, pt, xy, np.full(len(cam), 2.0), K)
    return prob, T, P


def test_jacobian_matches_central_differences():
    prob, _, _ = _problem(n_pts=40, outliers=0)
    rng = np.random.default_rng(1)
    x = ba.initial_vector(prob)
    x[: 6 * 3] += rng.normal(0, 0.01, 18)  # away from phi = 0, where the rotation Jacobian matters
    J = ba.jacobian(x, prob).toarray()
    Jn = np.zeros_like(J)
    for j in range(len(x)):
        d = np.zeros_like(x)
        d[j] = 1e-6
        Jn[:, j] = (ba.residuals(x + d, prob) - ba.residuals(x - d, prob)) / 2e-6
    assert np.abs(J - Jn).max() < 1e-4 * np.abs(J).max()
    assert set(zip(*ba.jacobian_sparsity(prob).nonzero())) >= set(zip(*np.nonzero(np.abs(Jn) > 1e-9)))


@pytest.mark.parametrize("solver", ["schur", "scipy"])
def test_solvers_reduce_the_robust_cost(solver):
    prob, T_true, _ = _problem()
    x0 = ba.initial_vector(prob)
    cost0 = ba.robust_cost(ba.residuals(x0, prob), 2.45)
    if solver == "schur":
        T, p, chi2 = ba.solve_schur(prob, 2.45, 10)
    else:
        T, p, chi2 = ba.solve(prob, 2.45, 60, lsmr_maxiter=None)
    assert np.isfinite(T).all() and np.isfinite(p).all()
    assert np.array_equal(T[:2], prob.T_CW[:2])  # fixed cameras untouched
    assert (chi2 < 5.991).sum() > 0.8 * len(chi2) if solver == "schur" else chi2.sum() < 0.5 * 4 * cost0


def test_schur_reaches_the_optimum():
    """The robust cost after the adjustment is no higher than at the true poses and points (so the
    solver found the minimum, not a point near its start), and the gross outliers stand out."""
    prob, T_true, P_true = _problem()
    T, p, chi2 = ba.solve_schur(prob, 2.45, 15)
    truth = ba.BaProblem(T_true, prob.fixed, P_true, prob.cam, prob.pt, prob.xy, prob.inv_sigma, K)
    cost_truth = ba.robust_cost(ba.residuals(ba.initial_vector(truth), truth), 2.45)
    solved = ba.BaProblem(T, prob.fixed, p, prob.cam, prob.pt, prob.xy, prob.inv_sigma, K)
    cost_solved = ba.robust_cost(ba.residuals(ba.initial_vector(solved), solved), 2.45)
    assert cost_solved <= cost_truth * 1.001
    assert np.abs(T[2:, :3, 3] - T_true[2:, :3, 3]).max() < 0.02  # m, from 3 cm start errors
    assert (chi2[:20] > 5.991).all() and np.median(chi2[20:]) < 2.0


def test_schur_blocks_equal_the_dense_normal_equations():
    """solve_schur's blocks H_pp, H_ll, H_pl, g are J^T W J and J^T W r of the sparse Jacobian."""
    prob, _, _ = _problem(n_pts=60, outliers=5)
    rng = np.random.default_rng(2)
    x = ba.initial_vector(prob) + rng.normal(0, 1e-3, len(ba.initial_vector(prob)))
    r = ba.residuals(x, prob)
    w = ba.huber_weights(r, 2.45)
    nf, n_pts = int((~prob.fixed).sum()), len(prob.p_W)
    Hpp, Hll, Hpl, gp, gl = ba.normal_blocks(x, prob, r, w, ba.normal_groups(prob, nf))
    J = ba.jacobian(x, prob).toarray()
    H = J.T @ (np.repeat(w, 2)[:, None] * J)
    g = J.T @ (np.repeat(w, 2) * r)
    nc = 6 * nf
    tol = 1e-9 * np.abs(H).max()
    for c in range(nf):
        assert np.allclose(Hpp[c], H[6 * c:6 * c + 6, 6 * c:6 * c + 6], atol=tol)
    assert np.allclose(H[:nc, :nc][~np.kron(np.eye(nf, dtype=bool), np.ones((6, 6), bool))], 0)
    for p in range(n_pts):
        assert np.allclose(Hll[p], H[nc + 3 * p:nc + 3 * p + 3, nc + 3 * p:nc + 3 * p + 3], atol=tol)
    assert np.allclose(Hpl, H[:nc, nc:], atol=tol)
    assert np.allclose(np.r_[gp, gl], g, atol=1e-9 * np.abs(g).max())
