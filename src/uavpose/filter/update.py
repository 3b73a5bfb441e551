"""The one measurement update (docs/design.md 3.3; the paper's (P31)-(P33)), twice: the readable
numpy routine :func:`joseph_update_reference` and the compiled :func:`joseph_update`, which the
tests compare to 1e-12 (tests/filter/test_update.py).

Both take the covariance ``P`` (n x n), the residual ``r`` (m), ``H`` (m x n, or m x k with k < n:
the columns after k are zero, as a model of the core states gives it), ``R`` (m x m), the gate
threshold on the NIS (``inf``: no gate) and the starts of the 3-vector rotation errors the reset
turns (the core's ``dtheta`` and every "rot" block), and return ``(status, nis, S, dx, P_new)``:
``status`` one of :data:`ACCEPTED`, :data:`GATED`, :data:`NOT_POSITIVE_DEFINITE` (``S`` has no
Cholesky factor), :data:`INVALID_COVARIANCE` (``P_new`` not finite or a variance <= 0) and, the
compiled one only, :data:`NON_FINITE_R`, ``_H``, ``_RESIDUAL``. Only :data:`ACCEPTED` comes with
``dx`` and ``P_new``; the caller changes nothing otherwise.

The compiled one uses the structure (what makes it some ten times faster on a 42-state filter):
the products with ``H`` run over its nonzero columns only (a visual pose touches a few blocks);
the Joseph form ``(I - KH) P (I - KH)^T + K R K^T`` is evaluated expanded, ``P - U K^T - K U^T +
K S K^T`` with ``U = P H^T`` (the same matrix for any gain K, in O(n^2 m) instead of O(n^3)), on
one triangle; the reset ``J P J^T`` turns only the rows and columns of the rotation errors.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .kernel import njit, quat_mul_exp

ACCEPTED, GATED, NOT_POSITIVE_DEFINITE, INVALID_COVARIANCE = 0, 1, 2, 3
NON_FINITE_RESIDUAL, NON_FINITE_H, NON_FINITE_R = 4, 5, 6


def reset_jacobian_rotations(n: int, dx: np.ndarray, rot_starts: np.ndarray) -> np.ndarray:
    """``J``: the identity, but ``I - [e x]/2`` on each rotation error ``e`` (docs/design.md 3.3 step 5)."""
    J = np.eye(n)
    for s in rot_starts:
        e = dx[s:s + 3]
        J[s:s + 3, s:s + 3] = np.eye(3) - 0.5 * np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
    return J


def joseph_update_reference(P: np.ndarray, r: np.ndarray, H: np.ndarray, R: np.ndarray, threshold: float,
                            rot_starts: np.ndarray):
    """Gate, gain, Joseph form, reset: the readable routine (the contract is the module's)."""
    n, m = P.shape[0], len(r)
    if H.shape[1] < n:
        H = np.hstack([H, np.zeros((m, n - H.shape[1]))])
    ph = P @ H.T
    S = H @ ph + R
    S = 0.5 * (S + S.T)
    try:
        cho = scipy.linalg.cho_factor(S, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        return NOT_POSITIVE_DEFINITE, float("nan"), S, None, None
    nis = float(r @ scipy.linalg.cho_solve(cho, r, check_finite=False))
    if nis > threshold:
        return GATED, nis, S, None, None
    K = scipy.linalg.cho_solve(cho, ph.T, check_finite=False).T
    dx = K @ r
    ikh = np.eye(n) - K @ H
    P_new = ikh @ P @ ikh.T + K @ R @ K.T  # Joseph form: symmetric and PSD for any gain
    J = reset_jacobian_rotations(n, dx, rot_starts)
    P_new = J @ P_new @ J.T
    P_new = 0.5 * (P_new + P_new.T)
    if not np.isfinite(P_new).all() or (np.diag(P_new) <= 0).any():
        return INVALID_COVARIANCE, nis, S, None, None
    return ACCEPTED, nis, S, dx, P_new


# ---------------------------------------------------------------- the compiled update


@njit(cache=True)
def _cholesky_lower(S):
    """Lower Cholesky factor of ``S`` (its lower triangle), and whether it exists (as LAPACK's potrf)."""
    m = S.shape[0]
    L = np.zeros((m, m))
    for j in range(m):
        d = S[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:  # also NaN
            return L, False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, m):
            s = S[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    return L, True


@njit(cache=True)
def _cho_solve(L, b):
    """``x`` with ``L L^T x = b``."""
    m = L.shape[0]
    y = np.empty(m)
    for i in range(m):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, m):
            s -= L[k, i] * y[k]
        y[i] = s / L[i, i]
    return y


@njit(cache=True)
def _gain(L, U):
    """``K = U S^-1``, ``S = L L^T``: :func:`_cho_solve` on each row of ``U``, into one array."""
    n, m = U.shape
    K = np.empty((n, m))
    for r in range(n):
        for i in range(m):
            s = U[r, i]
            for k in range(i):
                s -= L[i, k] * K[r, k]
            K[r, i] = s / L[i, i]
        for i in range(m - 1, -1, -1):
            s = K[r, i]
            for k in range(i + 1, m):
                s -= L[k, i] * K[r, k]
            K[r, i] = s / L[i, i]
    return K


@njit(cache=True)
def _all_finite(a):
    for v in a.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True)
def _gain_terms(P, H, R):
    """``U = P H^T`` over H's nonzero columns, and the symmetrized ``S = H U + R``."""
    n, m, k_cols = P.shape[0], H.shape[0], H.shape[1]
    cols = np.empty(k_cols, dtype=np.int64)
    nc = 0
    for c in range(k_cols):
        for a in range(m):
            if H[a, c] != 0.0:
                cols[nc] = c
                nc += 1
                break
    HT = np.empty((nc, m))  # H's nonzero columns, transposed: the inner loops run over m outputs at once
    for q in range(nc):
        for a in range(m):
            HT[q, a] = H[a, cols[q]]
    U = np.empty((n, m))
    for i in range(n):
        for a in range(m):
            s = 0.0
            for q in range(nc):
                s += P[i, cols[q]] * HT[q, a]
            U[i, a] = s
    S = np.empty((m, m))
    for a in range(m):
        for b in range(m):
            s = 0.0
            for q in range(nc):
                s += HT[q, a] * U[cols[q], b]
            S[a, b] = s + R[a, b]
    return U, 0.5 * (S + S.T)


@njit(cache=True)
def _joseph_expanded(P, U, K, S):
    """``P - U K^T - K U^T + K S K^T`` = ``P - U K^T + K D^T`` with ``D = K S - U`` (zero for
    the optimal gain, to rounding), on the upper triangle, mirrored."""
    n, m = P.shape[0], U.shape[1]
    D = np.empty((n, m))
    for i in range(n):
        for a in range(m):
            s = -U[i, a]
            for b in range(m):
                s += K[i, b] * S[b, a]
            D[i, a] = s
    out = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            s = 0.5 * (P[i, j] + P[j, i])
            for a in range(m):
                s += K[i, a] * D[j, a] - U[i, a] * K[j, a]
            out[i, j] = s
            out[j, i] = s
    return out


@njit(cache=True)
def _reset_rotations(P, dx, rot_starts):
    """``J P J^T`` in place, J the identity but ``G = I - [e x]/2`` on each rotation error ``e``
    (blocks apart: their factors commute), then symmetrized."""
    n = P.shape[0]
    for s in rot_starts:
        e0, e1, e2 = 0.5 * dx[s], 0.5 * dx[s + 1], 0.5 * dx[s + 2]
        G = np.array([[1.0, e2, -e1], [-e2, 1.0, e0], [e1, -e0, 1.0]])
        for j in range(n):
            p0, p1, p2 = P[s, j], P[s + 1, j], P[s + 2, j]
            for a in range(3):
                P[s + a, j] = G[a, 0] * p0 + G[a, 1] * p1 + G[a, 2] * p2
        for i in range(n):
            p0, p1, p2 = P[i, s], P[i, s + 1], P[i, s + 2]
            for a in range(3):
                P[i, s + a] = p0 * G[a, 0] + p1 * G[a, 1] + p2 * G[a, 2]
    for i in range(n):
        for j in range(i + 1, n):
            v = 0.5 * (P[i, j] + P[j, i])
            P[i, j] = v
            P[j, i] = v
    return P


@njit(cache=True)
def joseph_update(P, r, H, R, threshold, rot_starts):
    """The compiled update: same contract as :func:`joseph_update_reference` (the module's)."""
    n, m = P.shape[0], r.shape[0]
    empty_dx, empty_P = np.zeros(0), np.zeros((0, 0))
    if not _all_finite(r):
        return NON_FINITE_RESIDUAL, np.nan, np.zeros((m, m)), empty_dx, empty_P
    if not _all_finite(H):
        return NON_FINITE_H, np.nan, np.zeros((m, m)), empty_dx, empty_P
    if not _all_finite(R):
        return NON_FINITE_R, np.nan, np.zeros((m, m)), empty_dx, empty_P
    U, S = _gain_terms(P, H, R)
    L, ok = _cholesky_lower(S)
    if not ok:
        return NOT_POSITIVE_DEFINITE, np.nan, S, empty_dx, empty_P
    nis = 0.0
    y = _cho_solve(L, r)
    for a in range(m):
        nis += r[a] * y[a]
    if nis > threshold:
        return GATED, nis, S, empty_dx, empty_P
    K = _gain(L, U)
    dx = np.zeros(n)
    for i in range(n):
        for a in range(m):
            dx[i] += K[i, a] * r[a]
    P_new = _reset_rotations(_joseph_expanded(P, U, K, S), dx, rot_starts)
    for i in range(n):
        if not P_new[i, i] > 0.0:  # also NaN
            return INVALID_COVARIANCE, nis, S, empty_dx, empty_P
    if not _all_finite(P_new):  # an infinite diagonal, or a non-finite value off it
        return INVALID_COVARIANCE, nis, S, empty_dx, empty_P
    return ACCEPTED, nis, S, dx, P_new


@njit(cache=True)
def inject_core(x, dx):
    """The nominal state vector (16: p, q, v, b_a, b_g) with the core error ``dx[:15]`` injected,
    as :func:`uavpose.filter.state.inject` (``q <- q Exp(dtheta)``, normalized)."""
    out = np.empty(16)
    out[0:3] = x[0:3] + dx[0:3]
    out[3:7] = quat_mul_exp(x[3:7], dx[3:6])
    out[7:10] = x[7:10] + dx[6:9]
    out[10:13] = x[10:13] + dx[9:12]
    out[13:16] = x[13:16] + dx[12:15]
    return out
