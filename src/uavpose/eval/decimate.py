"""Thinning long series for figures: per pixel column the samples that hold its minimum and maximum.

A line through those samples, in time order, covers the same pixels as the full series at that
width (spikes stay visible); a flight of 30 000 samples drawn 800 columns wide keeps about 1 600.
Pure numpy; the figures in ``plots.py`` use it.
"""

from __future__ import annotations

import numpy as np


def minmax_indices(x: np.ndarray, y: np.ndarray, n_columns: int) -> np.ndarray:
    """Sorted indices into ``x``/``y`` (shape (N,)) that keep, in each of ``n_columns`` equal bins of
    ``x``, the first sample of the smallest and of the largest ``y``, the first non-finite ``y``
    (so gaps in a line stay gaps), and the first and last sample. ``x`` must be non-decreasing;
    when it is not, or when N <= 2 ``n_columns``, every index is returned."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    n = len(x)
    if n <= 2 * n_columns or n_columns < 1 or not np.all(np.diff(x) >= 0) or not np.isfinite(x[[0, -1]]).all():
        return np.arange(n)
    span = x[-1] - x[0]
    if span <= 0:
        return np.arange(n)
    col = np.minimum(((x - x[0]) / span * n_columns).astype(np.intp), n_columns - 1)
    starts = np.flatnonzero(np.r_[True, col[1:] != col[:-1]])
    finite = np.isfinite(y)
    lo = np.fmin.reduceat(np.where(finite, y, np.inf), starts)
    hi = np.fmax.reduceat(np.where(finite, y, -np.inf), starts)
    seg = np.cumsum(np.r_[True, col[1:] != col[:-1]]) - 1  # bin number of each sample, 0..len(starts)-1
    keep = np.zeros(n, dtype=bool)
    keep[[0, n - 1]] = True
    for hit in (finite & (y == lo[seg]), finite & (y == hi[seg]), ~finite):
        idx = np.flatnonzero(hit)
        keep[idx[np.r_[True, seg[idx[1:]] != seg[idx[:-1]]]] if len(idx) else idx] = True
    return np.flatnonzero(keep)
