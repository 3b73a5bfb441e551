"""Monocular scale by weighted least squares (DESIGN.md section 6; the paper's (P6)-(P9))."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import t as student_t

from uavpose.config import ScaleConfig
from uavpose.aiding.scale import ScaleEstimator, wls_scale

LAMBDA = 18.265  # the paper's outdoor scale
SEED = 9


def _pairs(rng: np.random.Generator, n: int, sigma_h: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """VO height changes z [VO units] for 0.3-1.0 m climbs, and range changes h = lambda z + noise [m]."""
    z = rng.uniform(0.3, 1.0, size=n) / LAMBDA * rng.choice([-1.0, 1.0], size=n)
    return z, LAMBDA * z + sigma_h * rng.normal(size=n)


# ---------------------------------------------------------------- wls_scale


def test_wls_recovers_lambda_exactly_from_noise_free_pairs() -> None:
    rng = np.random.default_rng(SEED)
    z, h = _pairs(rng, 10)
    for w in (np.ones(10), 0.98 ** np.arange(9, -1, -1.0), rng.uniform(0.1, 1.0, 10)):
        lam, sigma = wls_scale(z, h, w)
        assert abs(lam - LAMBDA) / LAMBDA < 1e-12
        assert sigma < 1e-12 * LAMBDA


def test_wls_is_the_weighted_formula() -> None:
    rng = np.random.default_rng(SEED)
    z, h = _pairs(rng, 7, 0.05)
    w = rng.uniform(0.2, 1.0, 7)
    lam, sigma = wls_scale(z, h, w)
    assert lam == pytest.approx(np.sum(w * z * h) / np.sum(w * z * z), rel=1e-14)
    s2 = np.sum(w * (h - lam * z) ** 2) / 6
    assert sigma == pytest.approx(np.sqrt(s2 / np.sum(w * z * z)), rel=1e-14)


def test_wls_degenerate_inputs() -> None:
    lam, sigma = wls_scale(np.array([0.02]), np.array([0.4]), np.ones(1))
    assert lam == pytest.approx(20.0) and sigma == float("inf")
    lam, sigma = wls_scale(np.array([]), np.array([]), np.array([]))
    assert np.isnan(lam) and sigma == float("inf")
    lam, sigma = wls_scale(np.zeros(3), np.ones(3), np.ones(3))
    assert np.isnan(lam) and sigma == float("inf")


@pytest.mark.parametrize("gamma", [1.0, 0.98])
def test_reported_sigma_covers_the_error(gamma: float) -> None:
    """2000 seeded trials of 10 pairs, noise 2 cm on h. With gamma = 1, (lambda_hat - lambda)/sigma is
    Student t with 9 dof, so |err| < 1.96 sigma in 91.8% of trials (SE 0.6% at 2000 trials).
    Measured: 0.910 (gamma 1), 0.909 (gamma 0.98): within [0.90, 0.99] and within 3 SE of 0.918."""
    rng = np.random.default_rng(SEED)
    n_trials, n = 2000, 10
    w = gamma ** np.arange(n - 1, -1, -1.0)
    inside = 0
    for _ in range(n_trials):
        z, h = _pairs(rng, n, 0.02)
        lam, sigma = wls_scale(z, h, w)
        inside += abs(lam - LAMBDA) < 1.96 * sigma
    frac = inside / n_trials
    assert 0.90 <= frac <= 0.99
    expected = 2 * student_t.cdf(1.96, n - 1) - 1
    assert abs(frac - expected) < 3 * np.sqrt(expected * (1 - expected) / n_trials) + (0.0 if gamma == 1.0 else 0.01)


# ---------------------------------------------------------------- ScaleEstimator


def _estimator(**kw) -> ScaleEstimator:
    return ScaleEstimator(ScaleConfig(**kw))


def test_gating_small_height_change_and_opposite_signs() -> None:
    est = _estimator()
    p = est.add(0.0, 0.5, 0.1 / LAMBDA, 0.1)  # |h| < min_dh_m (0.15)
    assert not p.used and p.reason == "small height change"
    p = est.add(0.5, 1.0, -0.5 / LAMBDA, 0.5)
    assert not p.used and p.reason == "opposite signs"
    p = est.add(1.0, 1.5, 0.0, 0.5)
    assert not p.used and p.reason == "no visual change"
    p = est.add(1.5, 2.0, 0.5 / LAMBDA, 0.5)
    assert p.used and p.reason == ""
    assert est.n_used == 1 and len(est.pairs) == 4
    assert len(est.history) == 1


def test_gating_outlier_against_current_fit() -> None:
    rng = np.random.default_rng(SEED)
    est = _estimator()
    for k in range(5):
        z = rng.uniform(0.3, 1.0) / LAMBDA
        assert est.add(k * 0.5, k * 0.5 + 0.5, z, LAMBDA * z + 0.01 * rng.normal()).used
    lam_before = est.estimate()
    z = 0.6 / LAMBDA
    p = est.add(3.0, 3.5, z, LAMBDA * z + 0.5)  # a spurious echo: 0.5 m off (> 4 x 0.02 m floor)
    assert not p.used and p.reason == "outlier"
    assert est.estimate() == lam_before
    assert est.add(3.5, 4.0, z, LAMBDA * z + 0.05).used  # 0.05 m < 4 x 0.02 m: kept


def test_no_outlier_gate_before_three_pairs() -> None:
    est = _estimator()
    assert est.add(0.0, 0.5, 0.5 / LAMBDA, 0.5).used
    assert est.add(0.5, 1.0, 0.5 / LAMBDA, 1.5).used  # inconsistent, but too few pairs to judge


def test_acceptance_needs_min_pairs() -> None:
    rng = np.random.default_rng(SEED)
    est = _estimator()
    for k in range(7):
        z = rng.uniform(0.3, 1.0) / LAMBDA
        est.add(k * 0.5, k * 0.5 + 0.5, z, LAMBDA * z)
        assert not est.accepted()  # perfect pairs, but n < 8
    z = 0.5 / LAMBDA
    est.add(4.0, 4.5, z, LAMBDA * z)
    assert est.n_used == 8 and est.accepted()
    lam, sigma = est.estimate()
    assert lam == pytest.approx(LAMBDA, rel=1e-12)
    t, lam_h, sig_h, n_h = est.history[-1]
    assert (t, n_h) == (4.5, 8) and lam_h == lam and sig_h == sigma


def test_acceptance_needs_relative_sigma_below_limit() -> None:
    """Eight pairs with 10 cm noise on 0.3-1 m climbs: sigma/lambda ~ 5% > 2%, not accepted; the
    same pairs with 5 mm noise are accepted."""
    for sigma_h, accepted in ((0.10, False), (0.005, True)):
        rng = np.random.default_rng(SEED)
        est = _estimator(outlier_sigma=1e9)
        for k in range(8):
            z = rng.uniform(0.3, 1.0) / LAMBDA
            est.add(k * 0.5, k * 0.5 + 0.5, z, LAMBDA * z + sigma_h * rng.normal())
        lam, sig = est.estimate()
        assert est.n_used == 8
        assert (sig / lam <= 0.02) is accepted
        assert est.accepted() is accepted


def test_a_wide_lambda_is_settled_once_the_climb_is_over() -> None:
    """accept_after_s: eight noisy pairs (sigma/lambda ~ 5 %) are not accepted, but once no pair
    has been used for that long they are settled on as they are; never before min_pairs, never
    with accept_after_s 0 (DESIGN.md 6's rule alone)."""
    for after_s in (3.0, 0.0):
        rng = np.random.default_rng(SEED)
        est = _estimator(outlier_sigma=1e9, accept_after_s=after_s)
        for k in range(8):
            z = rng.uniform(0.3, 1.0) / LAMBDA
            est.add(k * 0.5, k * 0.5 + 0.5, z, LAMBDA * z + 0.10 * rng.normal())
            assert not est.settled(100.0) or (k == 7 and after_s > 0)  # n < 8 before the last
        assert not est.accepted()
        assert not est.settled(4.0 + 2.9)  # the last pair ended at 4.0 s
        assert est.settled(4.0 + 3.0) is (after_s > 0)


def test_recency_weights() -> None:
    est = _estimator(gamma=0.9)
    for k in range(3):
        est.add(k, k + 0.5, 0.5 / LAMBDA, 0.5)
    np.testing.assert_allclose(est.weights(), [0.81, 0.9, 1.0])


def test_the_prior_of_lambda_as_a_state_needs_pairs_and_is_inflated() -> None:
    """ScaleEstimator.prior (vision.scale_mode "state"): none before prior_min_pairs pairs or with
    sigma/lambda above prior_max_rel_sigma; then the WLS value with its sigma times
    prior_sigma_factor, at least prior_min_rel_sigma of lambda."""
    rng = np.random.default_rng(SEED)
    cfg = ScaleConfig(min_dh_m=0.0, prior_min_pairs=3, prior_max_rel_sigma=0.2, prior_sigma_factor=2.0,
                      prior_min_rel_sigma=0.02)
    est = ScaleEstimator(cfg)
    z, h = _pairs(rng, 6, sigma_h=0.02)
    for k in range(2):
        est.add(k * 0.5, k * 0.5 + 0.5, z[k], h[k])
        assert est.prior() is None
    est.add(1.0, 1.5, z[2], h[2])
    lam, sig = est.estimate()
    prior = est.prior()
    assert prior is not None and prior[0] == lam and prior[1] == max(2.0 * sig, 0.02 * lam)
    noisy = ScaleEstimator(ScaleConfig(min_dh_m=0.0, prior_max_rel_sigma=1e-4))
    for k in range(6):
        noisy.add(k * 0.5, k * 0.5 + 0.5, z[k], h[k])
    assert noisy.n_used == 6 and noisy.prior() is None  # sigma/lambda above the limit
    exact = ScaleEstimator(cfg)
    for k in range(3):
        exact.add(k * 0.5, k * 0.5 + 0.5, z[k], LAMBDA * z[k])
    assert exact.prior() == pytest.approx((LAMBDA, 0.02 * LAMBDA))  # a zero WLS sigma: the floor
