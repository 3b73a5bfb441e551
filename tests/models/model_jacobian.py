"""The numeric measurement Jacobian the model tests compare each analytic H with."""

import numpy as np

from uavpose.filter.eskf import Idx, NominalState, inject


def numeric_h(fn, x: NominalState, eps: float = 1e-6) -> np.ndarray:
    """Column i: (r(inject(x, -eps e_i)) - r(inject(x, +eps e_i))) / (2 eps): r decreases by H dx."""
    m = len(np.atleast_1d(fn(x)))
    h = np.empty((m, Idx.N))
    for i in range(Idx.N):
        e = np.zeros(Idx.N)
        e[i] = eps
        h[:, i] = (np.atleast_1d(fn(inject(x, -e))) - np.atleast_1d(fn(inject(x, e)))) / (2 * eps)
    return h
