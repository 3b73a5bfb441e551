"""The compiled update against the numpy reference (uavpose.filter.update): the same status, NIS,
S, correction and covariance to 1e-12 on random covariances and measurements of every size the
filter sees (1- to 6-dimensional, 15 to 42 states, sparse and dense H, rotation blocks), the same
refusals, and the Eskf's two paths alike."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.errors import FilterError
from uavpose.filter import update as kf_update
from uavpose.filter.augmented import Constant

from .filter_helpers import SEED, make_filter, random_spd, random_state


def _case(rng: np.random.Generator, n: int, m: int, sparse: bool):
    P = random_spd(rng, n)
    H = rng.normal(size=(m, n))
    if sparse:  # a few blocks, as the visual pose's H
        H[:, rng.permutation(n)[: n // 2]] = 0.0
    R = np.diag(rng.uniform(1e-3, 1e-2, m))
    S = H @ P @ H.T + R
    r = np.linalg.cholesky(S) @ rng.normal(size=m)
    rot = np.array([3] + ([15, n - 3] if n >= 21 else []), dtype=np.int64)
    return P, r, H, R, rot


def _assert_same(a, b, P) -> None:
    assert a[0] == b[0]
    np.testing.assert_allclose(b[1], a[1], rtol=1e-12)
    np.testing.assert_allclose(b[2], a[2], rtol=0, atol=1e-12 * np.abs(a[2]).max())
    if a[0] == kf_update.ACCEPTED:
        np.testing.assert_allclose(b[3], a[3], rtol=0, atol=1e-12 * max(np.abs(a[3]).max(), 1.0))
        np.testing.assert_allclose(b[4], a[4], rtol=0, atol=1e-12 * np.abs(P).max())
        np.testing.assert_array_equal(b[4], b[4].T)


@pytest.mark.parametrize("n", [15, 21, 38, 42])
@pytest.mark.parametrize("m", [1, 2, 3, 4, 5, 6])
def test_compiled_update_equals_the_reference(n: int, m: int) -> None:
    rng = np.random.default_rng(SEED + 100 * n + m)
    for sparse in (False, True):
        P, r, H, R, rot = _case(rng, n, m, sparse)
        for threshold in (np.inf, 0.5 * float(r @ np.linalg.solve(H @ P @ H.T + R, r))):  # accepted, then gated
            a = kf_update.joseph_update_reference(P, r, H, R, threshold, rot)
            b = kf_update.joseph_update(P, r, H, R, threshold, rot)
            assert a[0] == (kf_update.ACCEPTED if threshold == np.inf else kf_update.GATED)
            _assert_same(a, b, P)


def test_a_core_model_with_15_columns_is_zero_beyond_them() -> None:
    rng = np.random.default_rng(SEED)
    P, r, H, R, rot = _case(rng, 42, 6, False)
    H[:, 15:] = 0.0
    a = kf_update.joseph_update_reference(P, r, H, R, np.inf, rot)
    b = kf_update.joseph_update(P, r, np.ascontiguousarray(H[:, :15]), R, np.inf, rot)
    _assert_same(a, b, P)


def test_both_refuse_alike() -> None:
    rng = np.random.default_rng(SEED + 1)
    P, r, H, R, rot = _case(rng, 21, 3, False)
    for args in ((P, r, H, -1e3 * np.eye(3)),):  # S not positive definite
        a = kf_update.joseph_update_reference(*args, np.inf, rot)
        b = kf_update.joseph_update(*args, np.inf, rot)
        assert a[0] == b[0] == kf_update.NOT_POSITIVE_DEFINITE
    Pz = P.copy()
    Pz[10, :] = Pz[:, 10] = 0.0  # a state with no variance (as a clone of nothing) keeps exactly zero
    a = kf_update.joseph_update_reference(Pz, r, H, R, np.inf, rot)
    b = kf_update.joseph_update(Pz, r, H, R, np.inf, rot)
    assert a[0] == b[0] == kf_update.INVALID_COVARIANCE
    for k, bad in enumerate((r, H, R)):
        bad = bad.copy()
        bad.flat[0] = np.nan
        args = [r, H, R]
        args[k] = bad
        assert kf_update.joseph_update(P, *args, np.inf, rot)[0] == kf_update.NON_FINITE_RESIDUAL + k


def test_the_filter_updates_alike_on_both_paths_and_refuses_untouched() -> None:
    rng = np.random.default_rng(SEED + 2)
    x0, P0 = random_state(rng), random_spd(rng)
    filters = []
    for reference in (True, False):
        kf = make_filter(x0, P0, 0.0)
        kf.reference_update = reference
        kf.add_block("rot", "rot", np.eye(3), np.eye(15)[3:6], 1e-4 * np.eye(3), Constant())
        kf.add_block("vec", "vec", np.zeros(2), np.eye(18)[0:2], 1e-4 * np.eye(2), Constant())
        filters.append(kf)
    H = rng.normal(size=(6, 20))
    for k in range(5):
        r = 0.05 * rng.normal(size=6)
        recs = [kf.update(r, H, 1e-3 * np.eye(6), kind="vo") for kf in filters]
        assert recs[0].accepted == recs[1].accepted and abs(recs[0].nis - recs[1].nis) <= 1e-12 * recs[0].nis
    ref, fast = filters
    np.testing.assert_allclose(fast.P, ref.P, rtol=0, atol=1e-12 * np.abs(ref.P).max())
    np.testing.assert_allclose(fast.x.as_vector(), ref.x.as_vector(), rtol=0, atol=1e-12)
    for name in ref.aug_x:
        np.testing.assert_allclose(fast.aug_x[name], ref.aug_x[name], rtol=0, atol=1e-12)
    for kf in filters:
        P, x = kf.P.copy(), kf.x.as_vector()
        with pytest.raises(FilterError, match="not positive definite"):
            kf.update(np.zeros(6), H, -1e3 * np.eye(6), kind="vo")
        with pytest.raises(FilterError, match="non-finite H"):
            kf.update(np.zeros(6), np.full((6, 20), np.nan), np.eye(6), kind="vo")
        np.testing.assert_array_equal(kf.P, P)
        np.testing.assert_array_equal(kf.x.as_vector(), x)
