"""Compiled steps of the augmented blocks between updates: the path-scale step and a block's
turn ``P <- A P A^T`` on its rows and columns, for numba; the readable functions in
:mod:`uavpose.filter.augmented` are the reference that tests/filter/test_augmented_kernel.py
compares these with to 1e-12. (The Gauss-Markov noise stays numpy: ``augmented._markov_step``.)"""

from __future__ import annotations

import numpy as np

from .kernel import njit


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
