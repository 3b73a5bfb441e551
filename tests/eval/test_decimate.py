"""decimate.minmax_indices: per pixel column the samples of the smallest and largest value."""

from __future__ import annotations

import numpy as np

from uavpose.eval.decimate import minmax_indices


def column_extremes(x: np.ndarray, y: np.ndarray, n_columns: int) -> tuple[np.ndarray, np.ndarray]:
    """Per column of ``x`` the smallest and largest finite ``y`` (NaN for an empty column)."""
    col = np.minimum(((x - x[0]) / (x[-1] - x[0]) * n_columns).astype(int), n_columns - 1)
    lo, hi = np.full(n_columns, np.nan), np.full(n_columns, np.nan)
    for c in range(n_columns):
        v = y[(col == c) & np.isfinite(y)]
        if len(v):
            lo[c], hi[c] = v.min(), v.max()
    return lo, hi


class TestMinmaxIndices:
    def test_keeps_every_columns_extremes_and_the_ends(self):
        rng = np.random.default_rng(0)
        x = np.sort(rng.uniform(0.0, 100.0, 30_000))
        y = np.cumsum(rng.normal(0.0, 1.0, len(x)))
        idx = minmax_indices(x, y, 800)
        assert idx[0] == 0 and idx[-1] == len(x) - 1
        assert np.all(np.diff(idx) > 0)
        assert len(idx) <= 2 * 800 + 2
        for a, b in zip(column_extremes(x, y, 800), column_extremes(x[idx], y[idx], 800)):
            np.testing.assert_array_equal(a, b)

    def test_a_one_sample_spike_stays(self):
        x = np.linspace(0.0, 1.0, 10_001)
        y = np.sin(2 * np.pi * x)
        y[4321] = 50.0
        y[7777] = -50.0
        idx = minmax_indices(x, y, 100)
        assert 4321 in idx and 7777 in idx
        assert len(idx) < 250

    def test_a_gap_stays_a_gap(self):
        x = np.linspace(0.0, 10.0, 5000)
        y = np.cos(x)
        y[2000:2100] = np.nan
        idx = minmax_indices(x, y, 200)
        assert np.isnan(y[idx]).any()
        assert np.isfinite(y[idx]).sum() <= 2 * 200 + 2

    def test_short_or_unordered_series_are_kept_whole(self):
        x = np.arange(100.0)
        np.testing.assert_array_equal(minmax_indices(x, x ** 2, 60), np.arange(100))
        shuffled = np.random.default_rng(1).permutation(5000).astype(float)
        np.testing.assert_array_equal(minmax_indices(shuffled, shuffled, 100), np.arange(5000))
        flat = np.zeros(5000)
        np.testing.assert_array_equal(minmax_indices(flat, np.arange(5000.0), 100), np.arange(5000))
