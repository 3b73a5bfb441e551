"""Compiled steps of the augmented blocks between updates: the same mathematics as
:func:`uavpose.filter.augmented.markov_transition` with its noise (``_markov_step``), the path-scale
step and the block's turn ``P <- A P A^T`` on its rows and columns, for numba; the readable
functions in :mod:`uavpose.filter.augmented` are the reference that
tests/filter/test_augmented_kernel.py compares these with to 1e-12."""

from __future__ import annotations

import numpy as np

from .kernel import njit


@njit(cache=True)
def markov_step(order, sigma, length, s, M, has_frame):
    """A Gauss-Markov block's transition ``A`` over ``s`` and the noise it gains,
    ``Q = P_inf - A P_inf A^T``, turned by its noise frame ``M`` (k x k) when ``has_frame``:
    ``Q <- K Q K^T``, ``K = diag(M, .., M)``."""
    k = sigma.shape[0]
    a = np.exp(-s / length)
    size = order * k
    A = np.zeros((size, size))
    pinf = np.empty(size)
    if order == 1:
        for i in range(k):
            A[i, i] = a
            pinf[i] = sigma[i] * sigma[i]
    else:
        b = 1.0 / length
        for i in range(k):
            A[i, i], A[i, k + i] = a * (1.0 + b * s), a * s
            A[k + i, i], A[k + i, k + i] = -a * b * b * s, a * (1.0 - b * s)
            pinf[i] = sigma[i] * sigma[i]
            pinf[k + i] = b * b * sigma[i] * sigma[i]
    Q = np.empty((size, size))
    for i in range(size):
        for j in range(size):
            acc = 0.0
            for m in range(size):
                acc += A[i, m] * pinf[m] * A[j, m]
            Q[i, j] = (pinf[i] if i == j else 0.0) - acc
    if has_frame:
        out = np.empty((size, size))
        for r in range(order):
            for c in range(order):
                for i in range(k):
                    for j in range(k):
                        acc = 0.0
                        for u in range(k):
                            for v in range(k):
                                acc += M[i, u] * Q[k * r + u, k * c + v] * M[j, v]
                        out[k * r + i, k * c + j] = acc
        Q = out
    return A, Q


@njit(cache=True)
def path_scale_step(q_psd, dt, d):
    """``psi <- psi + l dp``: ``A = [[I, d], [0, 1]]`` and the integrated walk's
    ``q dt [[d d^T / 3, d / 2], [d^T / 2, 1]]``."""
    A = np.eye(4)
    Q = np.empty((4, 4))
    q = q_psd * dt
    for i in range(3):
        A[i, 3] = d[i]
        for j in range(3):
            Q[i, j] = q * (d[i] * d[j] / 3.0)
        Q[i, 3] = Q[3, i] = q * (d[i] / 2.0)
    Q[3, 3] = q
    return A, Q


@njit(cache=True)
def turn_block(P, start, A, Q):
    """In place: the block at ``start`` (size of A) turned, ``P[:, b] <- P[:, b] A^T``,
    ``P[b, :] <- A P[b, :]``, then ``P[b, b] += Q``."""
    n, k = P.shape[0], A.shape[0]
    tmp = np.empty(k)
    for i in range(n):
        for a in range(k):
            acc = 0.0
            for c in range(k):
                acc += P[i, start + c] * A[a, c]
            tmp[a] = acc
        for a in range(k):
            P[i, start + a] = tmp[a]
    for j in range(n):
        for a in range(k):
            acc = 0.0
            for c in range(k):
                acc += A[a, c] * P[start + c, j]
            tmp[a] = acc
        for a in range(k):
            P[start + a, j] = tmp[a]
    for a in range(k):
        for c in range(k):
            P[start + a, start + c] += Q[a, c]
