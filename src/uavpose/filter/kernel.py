"""Compiled batch prediction: the hot loop (IMU mechanization + covariance) of :mod:`uavpose.filter.eskf`.

The same mathematics as :func:`uavpose.filter.ins.ins_step` and, in
:mod:`uavpose.filter.propagation`, :func:`error_jacobians`, :func:`discretize` and
:func:`covariance_step` (the readable reference, which the tests compare with this to 1e-12),
written as explicit loops for numba. The structure is used: F is filled from its nonzero blocks,
and ``G Q_c G^T`` is diagonal. The parts of one step are inlined into the loop of
:func:`propagate` (no call per sample). Without numba the same code runs as plain Python (slow,
but identical).
"""

from __future__ import annotations

import numpy as np

try:  # numba is a hard dependency; the fallback keeps the module importable for debugging
    from numba import njit
except ImportError:  # pragma: no cover
    def njit(*args, **kwargs):  # type: ignore[no-redef]
        def wrap(fn):
            return fn
        return wrap if not args or not callable(args[0]) else args[0]


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _quat_to_rot(q):
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r


@njit(cache=True)
def quat_mul_exp(q, s):
    a2 = s[0] * s[0] + s[1] * s[1] + s[2] * s[2]
    if a2 < 1e-12:
        c = 1.0 - a2 / 8.0
        k = 0.5 - a2 / 48.0
    else:
        a = np.sqrt(a2)
        c = np.cos(0.5 * a)
        k = np.sin(0.5 * a) / a
    e = np.array([c, s[0] * k, s[1] * k, s[2] * k])
    w1, x1, y1, z1 = q[0], q[1], q[2], q[3]
    w2, x2, y2, z2 = e[0], e[1], e[2], e[3]
    out = np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )
    n = np.sqrt(out[0] ** 2 + out[1] ** 2 + out[2] ** 2 + out[3] ** 2)
    return out / n


@njit(cache=True)
def _skew(a):
    m = np.zeros((3, 3))
    m[0, 1] = -a[2]
    m[0, 2] = a[1]
    m[1, 0] = a[2]
    m[1, 2] = -a[0]
    m[2, 0] = -a[1]
    m[2, 1] = a[0]
    return m


def _phi_pattern() -> tuple[np.ndarray, np.ndarray]:
    """The columns where each row of Phi can be nonzero (from the blocks of F and F^2, docs/design.md 3.1):
    p: p (diagonal), theta, v (diagonal), b_a; theta: theta, b_g; v: theta, v (diagonal), b_a,
    b_g; b_a, b_g: their diagonal. Padded with -1; and the count per row."""
    blocks = {0: (3, 9), 1: (3, 12), 2: (3, 9, 12)}  # full 3x3 blocks per row block
    cols = np.full((15, 10), -1, dtype=np.int64)
    nnz = np.zeros(15, dtype=np.int64)
    for i in range(15):
        own = [i] + ([6 + i] if i < 3 else [])  # the diagonal, and p's dt I on v
        row = sorted(set(own + [c for start in blocks.get(i // 3, ()) for c in range(start, start + 3)]))
        cols[i, :len(row)] = row
        nnz[i] = len(row)
    return cols, nnz


_PHI_COLS, _PHI_NNZ = _phi_pattern()


@njit(cache=True, inline="always")
def _mm3(a, b):
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    return out


@njit(cache=True, inline="always")
def _mv3(a, v):
    return np.array([a[0, 0] * v[0] + a[0, 1] * v[1] + a[0, 2] * v[2],
                     a[1, 0] * v[0] + a[1, 1] * v[1] + a[1, 2] * v[2],
                     a[2, 0] * v[0] + a[2, 1] * v[1] + a[2, 2] * v[2]])


@njit(cache=True)
def _phi(phi, r, w, f, dt):
    """Phi = I + F dt + (F dt)^2 / 2 with F of docs/design.md 3.1, written into ``phi`` (the
    identity, or the last step's Phi: the same entries are set), from F's and F^2's nonzero
    blocks (``(F^2)_{p,theta} = -R[f x]``, ``_{p,ba} = -R``, ``_{theta,theta} = [w x]^2``,
    ``_{theta,bg} = [w x]``, ``_{v,theta} = R[f x][w x]``, ``_{v,bg} = R[f x]``)."""
    wx = _skew(w)
    rfx = _mm3(r, _skew(f))
    wx2 = _mm3(wx, wx)
    rfxwx = _mm3(rfx, wx)
    h = 0.5 * dt * dt
    for i in range(3):
        phi[i, 6 + i] = dt
        for j in range(3):
            eye = 1.0 if i == j else 0.0
            phi[i, 3 + j] = -h * rfx[i, j]
            phi[i, 9 + j] = -h * r[i, j]
            phi[3 + i, 3 + j] = eye - dt * wx[i, j] + h * wx2[i, j]
            phi[3 + i, 12 + j] = -dt * eye + h * wx[i, j]
            phi[6 + i, 3 + j] = -dt * rfx[i, j] + h * rfxwx[i, j]
            phi[6 + i, 9 + j] = -dt * r[i, j]
            phi[6 + i, 12 + j] = h * rfx[i, j]


@njit(cache=True, inline="always")
def _mechanize(p, q, v, dth_prev, dv_prev, w0, w1, f0, f1, dt, g_W):
    """One INS step (as :func:`uavpose.filter.ins.ins_step`): the new p, q, v, this step's
    increments and the attitude at its start."""
    dth = 0.5 * (w0 + w1) * dt
    dv = 0.5 * (f0 + f1) * dt
    sigma = dth + _cross(dth_prev, dth) / 12.0
    r0 = _quat_to_rot(q)
    dvc = dv + 0.5 * _cross(dth, dv) + (_cross(dth_prev, dv) + _cross(dv_prev, dth)) / 12.0
    q_new = quat_mul_exp(q, sigma)
    v_new = v + _mv3(r0, dvc) + g_W * dt
    p_new = p + 0.5 * (v + v_new) * dt
    return p_new, q_new, v_new, dth, dv, r0


@njit(cache=True, inline="always")
def _covariance_step(P, phi, gqg_diag, dt, T, out):
    """``out <- Phi P Phi^T + Q_d`` with ``Q_d = 0.5 (Phi D Phi^T + D) dt`` and ``D = G Qc G^T``
    diagonal (isotropic noise), as ``Phi (P + D dt/2) Phi^T + D dt/2``; over Phi's nonzero
    entries, on one triangle (symmetric). ``P`` gets ``D dt/2`` on its diagonal; ``T`` is work."""
    for i in range(15):
        P[i, i] += 0.5 * dt * gqg_diag[i]
    _phi_times(phi, P, T)
    for i in range(15):
        for j in range(i, 15):
            s = 0.0
            for q in range(_PHI_NNZ[j]):
                c = _PHI_COLS[j, q]
                s += T[i, c] * phi[j, c]
            out[i, j] = s
        out[i, i] += 0.5 * dt * gqg_diag[i]
    for i in range(15):
        for j in range(i + 1, 15):
            out[j, i] = out[i, j]


@njit(cache=True, inline="always")
def _phi_times(phi, A, out):
    """``out <- Phi A`` over Phi's nonzero entries (A: 15 rows)."""
    out[:, :] = 0.0
    for i in range(15):
        for q in range(_PHI_NNZ[i]):
            c = _PHI_COLS[i, q]
            f = phi[i, c]
            for j in range(A.shape[1]):
                out[i, j] += f * A[c, j]


@njit(cache=True, inline="always")
def _pack(p, q, v, ba, bg):
    xo = np.empty(16)
    xo[0:3] = p
    xo[3:7] = q
    xo[7:10] = v
    xo[10:13] = ba
    xo[13:16] = bg
    return xo


@njit(cache=True)
def propagate(x, P, prev_dth, prev_dv, t_last, w_last, f_last, ts, ws, fs, g_W, gqg_diag, P_ca):
    """Propagate the nominal state ``x`` (16: p, q, v, b_a, b_g) and ``P`` through the samples;
    ``P_ca`` (15 x a) is the cross-covariance with augmented states that stay put: ``Phi P_ca``.

    Returns the final x, P, increments, per-sample p, q, v and diag(P), the final P_ca, and the
    distance the body travelled and its horizontal part (the sums of the steps' lengths).
    """
    n = ts.shape[0]
    p, q, v = x[0:3].copy(), x[3:7].copy(), x[7:10].copy()
    ba, bg = x[10:13].copy(), x[13:16].copy()
    P = P.copy()
    P_ca = P_ca.copy()
    P_next, T, P_ca_next = np.empty((15, 15)), np.empty((15, 15)), np.empty_like(P_ca)  # work, swapped per step
    phi = np.eye(15)
    dth_prev, dv_prev = prev_dth.copy(), prev_dv.copy()
    t0 = t_last
    w0 = w_last - bg
    f0 = f_last - ba
    p_out = np.empty((n, 3))
    q_out = np.empty((n, 4))
    v_out = np.empty((n, 3))
    pd_out = np.empty((n, 15))
    dist, dist_h = 0.0, 0.0
    for k in range(n):
        dt = ts[k] - t0
        w1 = ws[k] - bg
        f1 = fs[k] - ba
        p_old = p
        p, q, v, dth_prev, dv_prev, r0 = _mechanize(p, q, v, dth_prev, dv_prev, w0, w1, f0, f1, dt, g_W)
        d0, d1, d2 = p[0] - p_old[0], p[1] - p_old[1], p[2] - p_old[2]
        dist += np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        dist_h += np.sqrt(d0 * d0 + d1 * d1)
        _phi(phi, r0, 0.5 * (w0 + w1), 0.5 * (f0 + f1), dt)
        _covariance_step(P, phi, gqg_diag, dt, T, P_next)
        P, P_next = P_next, P
        _phi_times(phi, P_ca, P_ca_next)
        P_ca, P_ca_next = P_ca_next, P_ca
        t0, w0, f0 = ts[k], w1, f1
        p_out[k] = p
        q_out[k] = q
        v_out[k] = v
        for i in range(15):
            pd_out[k, i] = P[i, i]
    return _pack(p, q, v, ba, bg), P, dth_prev, dv_prev, p_out, q_out, v_out, pd_out, P_ca, dist, dist_h


@njit(cache=True)
def check_batch(t_last, ts, ws, fs, max_gap_s):
    """The batch's samples checked before anything changes: ``(code, k, gaps)`` with ``code`` 0
    (valid), 1, 2, 3 (a non-finite time, gyro or acc value, first in sample ``k``) or 4 (the time
    step to sample ``k`` not positive), and ``gaps`` the steps longer than ``max_gap_s``."""
    n = ts.shape[0]
    for k in range(n):
        if not np.isfinite(ts[k]):
            return 1, k, 0
    for code, a in ((2, ws), (3, fs)):
        for k in range(n):
            for j in range(a.shape[1]):
                if not np.isfinite(a[k, j]):
                    return code, k, 0
    gaps = 0
    t0 = t_last
    for k in range(n):
        dt = ts[k] - t0
        if not dt > 0.0:
            return 4, k, 0
        if dt > max_gap_s:
            gaps += 1
        t0 = ts[k]
    return 0, 0, gaps


@njit(cache=True)
def positive_semidefinite_to_rounding(P, rel):
    """True when ``P + c I`` has a Cholesky factor, ``c = rel * max(diag P)``: then the smallest
    eigenvalue of P is above ``-c``, and ``c`` is at most ``rel`` times the largest (a cheap,
    sufficient check; False says only "look closer"). Reads P's lower triangle."""
    n = P.shape[0]
    c = 0.0
    for i in range(n):
        c = max(c, P[i, i])
    c *= rel
    L = np.zeros((n, n))
    for j in range(n):
        d = P[j, j] + c
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return False
        L[j, j] = np.sqrt(d)
        for i in range(j + 1, n):
            s = P[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    return True


@njit(cache=True)
def with_core_blocks(P, P_cc, P_ca):
    """A copy of ``P`` with its core block ``P_cc`` (15 x 15) and core-augmented block ``P_ca``
    (15 x a, mirrored) replaced: the full covariance after a batch of :func:`propagate`."""
    out = P.copy()
    nc = P_cc.shape[0]
    for i in range(nc):
        for j in range(nc):
            out[i, j] = P_cc[i, j]
        for j in range(P_ca.shape[1]):
            out[i, nc + j] = P_ca[i, j]
            out[nc + j, i] = P_ca[i, j]
    return out
