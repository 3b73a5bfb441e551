"""consistency: pose/state error convention, NEES against chi-square bounds, NIS summaries."""

from __future__ import annotations

import numpy as np
import pytest
from eval_helpers import synthetic_trajectory
from scipy.spatial.transform import Rotation
from scipy.stats import chi2, gamma

from uavpose.filter.eskf import Innovation
from uavpose.errors import InputError
from uavpose.eval.consistency import (
    chi2_bounds,
    chi2_ppf,
    anees_over_matched_runs,
    anees_over_runs,
    consistency_over_runs,
    gated_chi2_bounds,
    nees,
    nees_summary,
    nis_summary,
    pose_error_vector,
    state_error_vector,
)
from uavpose.geometry import quat_exp, quat_mul, quat_xyzw_to_wxyz


def random_spd(rng: np.random.Generator, n: int, d: int) -> np.ndarray:
    a = rng.normal(size=(n, d, d)) * rng.uniform(0.01, 1.0, size=(n, 1, d))
    return a @ np.swapaxes(a, 1, 2) + 1e-4 * np.eye(d)


def perturb(p, q, dx):
    """truth = estimate ⊕ dx with the filter's convention (position additive, attitude right)."""
    return p + dx[:, :3], np.array([quat_mul(qk, quat_exp(d)) for qk, d in zip(q, dx[:, 3:6])])


class TestChi2Bounds:
    def test_values(self):
        lo, hi = chi2_bounds(6, 1)
        assert (lo, hi) == pytest.approx((chi2.ppf(0.025, 6), chi2.ppf(0.975, 6)))
        assert chi2_bounds(3, 50) == pytest.approx(tuple(chi2.ppf([0.025, 0.975], 150) / 50))

    def test_narrow_with_more_runs(self):
        lo1, hi1 = chi2_bounds(15, 1)
        lo, hi = chi2_bounds(15, 100)
        assert lo1 < lo < 15 < hi < hi1

    def test_bad_arguments(self):
        with pytest.raises(InputError):
            chi2_bounds(0, 10)


class TestChi2Ppf:
    """Without scipy.stats (for a fast report start), to the last bit of scipy.stats' own numbers."""

    def test_bit_identical_to_scipy_stats(self):
        q = np.array([1e-6, 0.0005, 0.025, 0.5, 0.975, 0.999, 1 - 1e-9])
        for dof in (1, 2, 3, 6, 15, 150, 29000 * 6):
            np.testing.assert_array_equal(chi2_ppf(q, dof), chi2.ppf(q, dof))
        n = np.array([1, 7, 40, 1000])
        np.testing.assert_array_equal(chi2_ppf(0.025, 6 * n), chi2.ppf(0.025, 6 * n))

    def test_gated_bounds_are_scipy_stats_formula_to_the_bit(self):
        for dof, n, gate in ((1, 3000, 0.999), (6, 29000, 0.999), (3, 10, 0.99)):
            c = chi2.ppf(gate, dof)
            m1 = dof * chi2.cdf(c, dof + 2) / gate
            m2 = dof * (dof + 2) * chi2.cdf(c, dof + 4) / gate
            var = m2 - m1 * m1
            lo, hi = gamma.ppf([(1 - 0.95) / 2, (1 + 0.95) / 2], n * m1 * m1 / var, scale=var / m1) / n
            assert gated_chi2_bounds(dof, n, 0.95, gate) == (float(lo), float(hi))


class TestGatedChi2Bounds:
    def test_no_gate_is_the_chi2_interval(self):
        assert gated_chi2_bounds(6, 500) == chi2_bounds(6, 500)
        assert gated_chi2_bounds(6, 500, gate_probability=1 - 1e-12) == pytest.approx(chi2_bounds(6, 500), rel=1e-6)

    def test_the_accepted_mean_of_a_consistent_gated_filter_is_inside(self):
        """Monte Carlo: chi-square(6) values, those under the 0.999 gate kept; their mean lies in
        the gated interval in ~95 % of trials. The ungated interval, over this many values, misses
        them far more often (the gate takes 0.02 off the mean)."""
        rng = np.random.default_rng(3)
        cut = chi2.ppf(0.999, 6)
        x = rng.chisquare(6, (400, 20000))
        kept = [r[r < cut] for r in x]
        means = np.array([k.mean() for k in kept])
        inside = [lo <= m <= hi for m, (lo, hi) in zip(means, (gated_chi2_bounds(6, len(k), gate_probability=0.999) for k in kept))]
        assert np.mean(inside) == pytest.approx(0.95, abs=0.03)
        plain = [lo <= m <= hi for m, (lo, hi) in zip(means, (chi2_bounds(6, len(k)) for k in kept))]
        assert np.mean(plain) < np.mean(inside) - 0.04  # measured 0.885 against 0.95 (400 trials)

    def test_bad_arguments(self):
        with pytest.raises(InputError, match="gated_chi2_bounds"):
            gated_chi2_bounds(6, 10, gate_probability=1.5)


class TestPoseError:
    def test_recovers_known_right_perturbation(self):
        traj = synthetic_trajectory(n=50, seed=1)
        dx = np.random.default_rng(1).normal(0, 0.1, (50, 6))
        p_gt, q_gt = perturb(traj.p, traj.q_wxyz, dx)
        np.testing.assert_allclose(pose_error_vector(traj.p, traj.q_wxyz, p_gt, q_gt), dx, atol=1e-12)

    def test_attitude_part_matches_scipy(self):
        rng = np.random.default_rng(2)
        r_est, r_gt = Rotation.random(20, random_state=rng), Rotation.random(20, random_state=rng)
        to_wxyz = lambda r: quat_xyzw_to_wxyz(r.as_quat())  # noqa: E731
        err = pose_error_vector(np.zeros((20, 3)), to_wxyz(r_est), np.zeros((20, 3)), to_wxyz(r_gt))
        np.testing.assert_allclose(err[:, 3:], (r_est.inv() * r_gt).as_rotvec(), atol=1e-12)


class TestNees:
    @pytest.mark.parametrize("d", [6, 15])
    def test_gaussian_errors_with_their_covariance_are_consistent(self, d):
        rng = np.random.default_rng(100 + d)
        n = 2000
        p = random_spd(rng, n, d)
        err = np.einsum("nij,nj->ni", np.linalg.cholesky(p), rng.normal(size=(n, d)))
        summary = nees_summary(nees(err, p), d)
        assert summary["mean_inside"], summary
        assert summary["fraction_inside_single"] == pytest.approx(0.95, abs=0.02)
        # an overconfident filter (P four times too small) is caught
        assert not nees_summary(nees(err, p / 4.0), d)["mean_inside"]

    def test_pose_nees_end_to_end_in_the_filters_convention(self):
        rng = np.random.default_rng(7)
        est = synthetic_trajectory(n=1500, seed=7)
        p = random_spd(rng, len(est), 6) * 0.05**2  # attitude sigmas well below pi (no Log wrap)
        dx = np.einsum("nij,nj->ni", np.linalg.cholesky(p), rng.normal(size=(len(est), 6)))
        p_gt, q_gt = perturb(est.p, est.q_wxyz, dx)
        values = nees(pose_error_vector(est.p, est.q_wxyz, p_gt, q_gt), p)
        lo, hi = chi2_bounds(6, len(values))
        assert lo <= values.mean() <= hi

    def test_matches_explicit_inverse(self):
        rng = np.random.default_rng(3)
        p = random_spd(rng, 5, 4)
        e = rng.normal(size=(5, 4))
        want = [ek @ np.linalg.inv(pk) @ ek for ek, pk in zip(e, p)]
        np.testing.assert_allclose(nees(e, p), want, rtol=1e-10)

    def test_refuses_non_positive_definite(self):
        with pytest.raises(InputError, match="positive definite"):
            nees(np.ones((1, 2)), -np.eye(2)[None])


def test_full_state_error_order():
    rng = np.random.default_rng(4)
    est = synthetic_trajectory(n=10, seed=4)
    dx = rng.normal(0, 0.1, (10, 15))
    p_gt, q_gt = perturb(est.p, est.q_wxyz, dx)
    zeros = np.zeros((10, 3))
    e = {"p_WB": est.p, "q_WB": est.q_wxyz, "v_WB": zeros, "b_a": zeros, "b_g": zeros}
    t = {"p_WB": p_gt, "q_WB": q_gt, "v_WB": dx[:, 6:9], "b_a": dx[:, 9:12], "b_g": dx[:, 12:15]}
    np.testing.assert_allclose(state_error_vector(e, t), dx, atol=1e-12)
    with pytest.raises(InputError, match="v_WB"):
        state_error_vector(e, {"p_WB": p_gt, "q_WB": q_gt})


def test_nis_summary_per_type():
    rng = np.random.default_rng(5)
    records = [{"type": "range", "t": 0.1 * k, "nis": float(v), "dof": 1, "accepted": v < 10.8} for k, v in enumerate(rng.chisquare(1, 400))]
    records.append({"type": "range", "t": 99.0, "nis": 50.0, "dof": 1, "accepted": False})
    for k in range(300):
        r = rng.normal(size=6)
        records.append(Innovation("visual_pose", 0.04 * k, r, np.eye(6), float(r @ r), True))
    out = nis_summary(records)
    assert set(out) == {"range", "visual_pose"}
    assert out["range"]["n"] == 401 and out["range"]["gated"] == 401 - out["range"]["accepted"] >= 1
    assert out["visual_pose"]["dof"] == 6 and out["visual_pose"]["accepted"] == 300
    assert out["visual_pose"]["mean_inside"]
    lo, hi = out["visual_pose"]["bounds"]
    assert lo < 6 < hi


def _random_walk_kf_nees(rng, runs: int, steps: int, q: float = 1e-4, r: float = 1.0) -> np.ndarray:
    """NEES of an exactly consistent scalar Kalman filter (random walk, noisy position), whose
    errors are correlated over ~sqrt(r/q) = 100 steps: (runs, steps)."""
    out = np.empty((runs, steps))
    for i in range(runs):
        x, xh, p = rng.normal(), 0.0, 1.0
        for k in range(steps):
            x += rng.normal(0.0, np.sqrt(q))
            p += q
            g = p / (p + r)
            xh += g * (x + rng.normal(0.0, np.sqrt(r)) - xh)
            p *= 1.0 - g
            out[i, k] = (x - xh) ** 2 / p
    return out


class TestAneesOverRuns:
    def test_a_consistent_filter_with_correlated_errors_is_inside_per_time_not_pooled(self):
        """Why the N-run check: pooled over time the interval is too narrow for correlated samples."""
        rng = np.random.default_rng(11)
        trials = [_random_walk_kf_nees(rng, 10, 120) for _ in range(40)]
        fractions = [anees_over_runs(t, 1)["fraction_inside"] for t in trials]
        assert np.mean(fractions) == pytest.approx(0.95, abs=0.03)
        pooled = [chi2_bounds(1, t.size) for t in trials]
        rejected = np.mean([not lo <= t.mean() <= hi for t, (lo, hi) in zip(trials, pooled)])
        assert rejected > 0.4  # a correct filter; the pooled interval is wrong for it

    def test_reports_the_side_of_the_misses(self):
        rng = np.random.default_rng(8)
        r = anees_over_runs(3.0 * rng.chisquare(3, (10, 500)), 3)  # overconfident by 3: misses above
        assert r["fraction_above"] > 0.9 and r["fraction_below"] == 0.0
        assert r["fraction_inside"] + r["fraction_above"] + r["fraction_below"] == pytest.approx(1.0)

    def test_an_overconfident_filter_is_caught(self):
        rng = np.random.default_rng(12)
        values = _random_walk_kf_nees(rng, 10, 120) * 2.0  # P half the truth
        assert anees_over_runs(values, 1)["fraction_inside"] < 0.6

    def test_missing_samples_and_bad_shapes(self):
        v = np.full((3, 4), np.nan)
        v[:, 0] = [1.0, 2.0, 3.0]
        v[0, 1] = 1.5
        out = anees_over_runs(v, 1)
        assert out["times"] == 2 and out["runs"] == 3
        np.testing.assert_allclose(out["anees"], [2.0, 1.5])
        with pytest.raises(InputError):
            anees_over_runs(np.full((2, 2), np.nan), 1)
        with pytest.raises(InputError):
            anees_over_runs(np.ones(3), 1)


class TestConsistencyOverRuns:
    def test_series_are_matched_by_time_to_a_millisecond(self):
        a = {"t_s": [1.0, 2.0, 3.0], "values": [1.0, 2.0, 3.0]}
        b = {"t_s": [1.0004, 2.0, 4.0], "values": [3.0, 4.0, 5.0]}  # 1.0004 is a's 1.0; 4.0 only b's
        r = anees_over_matched_runs([a, b], 1)
        grid = np.array([[1.0, 2.0, 3.0, np.nan], [3.0, 4.0, np.nan, 5.0]])
        expected = anees_over_runs(grid, 1)
        assert r["times"] == 4 and r["runs"] == 2
        assert r == {k: expected[k] for k in r}
        assert r["mean"] == pytest.approx(np.mean([2.0, 3.0, 3.0, 5.0]))

    def test_nis_pooled_over_runs_by_accepted_updates(self):
        rng = np.random.default_rng(4)
        per_run = []
        for n in (300, 100):
            v = rng.chisquare(2, n)
            t = list(np.arange(n) * 0.1)
            recs = [Innovation("vo", ti, np.zeros(2), np.eye(2), float(x), True) for ti, x in zip(t, v)]
            per_run.append({"nis": nis_summary(recs), "nis_series": {"vo": {"t_s": t, "values": list(v)}},
                            "pose_nees": {"t_s": t, "values": list(v)}})
        out = consistency_over_runs(per_run)
        vo = out["nis"]["vo"]
        pooled = (per_run[0]["nis"]["vo"]["mean_nis"] * 300 + per_run[1]["nis"]["vo"]["mean_nis"] * 100) / 400
        assert vo["accepted"] == 400 and vo["gated"] == 0 and vo["mean_nis"] == pytest.approx(pooled)
        assert list(vo["bounds"]) == list(gated_chi2_bounds(2, 400))
        assert vo["over_runs"]["runs"] == 2 and vo["over_runs"]["times"] == 300
        assert out["pose_nees"]["times"] == 300 and "state_nees" not in out  # only when every run has it
