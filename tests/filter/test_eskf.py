"""The ESKF (DESIGN.md section 3): the batch kernel against the reference path, a Monte Carlo
check of the propagated covariance, and the one update routine's contract. F, G and Phi are in
test_propagation, the reset Jacobian in test_state, the augmented states in test_augmented."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from uavpose.config import ImuConfig
from uavpose.errors import FilterError, InputError
from uavpose.filter.eskf import Eskf, Idx, NominalState, inject, reset_jacobian
from uavpose.geometry import quat_normalize, quat_to_rot, quats_to_rots, so3_exp, so3_log
from uavpose.sim.trajectory import constant_rate

from .filter_helpers import F0, F1, SEED, W0, W1, make_filter, random_imu, random_spd, random_state


# ---------------------------------------------------------------- predict_batch == predict


def test_predict_batch_equals_repeated_predict() -> None:
    rng = np.random.default_rng(SEED)
    x, p0 = random_state(rng), random_spd(rng)
    t, gyro, acc = random_imu(rng, 300, 1.0)
    a, b = make_filter(x, p0, 1.0), make_filter(x, p0, 1.0)
    # a non-zero previous increment, so the coning/sculling terms are exercised from the start
    a.predict(1.004, W0, F0)
    b.predict(1.004, W0, F0)
    t = t + 0.004
    out = a.predict_batch(t, gyro, acc)
    p_diag = []
    for k in range(len(t)):
        b.predict(t[k], gyro[k], acc[k])
        p_diag.append(np.diag(b.P).copy())
        if k in (0, 150):
            np.testing.assert_allclose(out["p"][k], b.x.p_WB, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(out["q"][k], b.x.q_WB, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(a.x.as_vector(), b.x.as_vector(), rtol=1e-12, atol=1e-13)
    assert np.abs(a.P - b.P).max() <= 1e-12 * np.abs(b.P).max()
    np.testing.assert_allclose(out["P_diag"], np.array(p_diag), rtol=1e-11, atol=0)
    np.testing.assert_allclose(a.prev.dtheta, b.prev.dtheta, rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(a.prev.dv, b.prev.dv, rtol=1e-12, atol=1e-16)
    assert a.t_s == b.t_s
    assert a.imu_gaps == b.imu_gaps == 1
    # and the two continue identically
    a.predict(t[-1] + 0.005, W1, F1)
    b.predict(t[-1] + 0.005, W1, F1)
    np.testing.assert_allclose(a.x.as_vector(), b.x.as_vector(), rtol=1e-12, atol=1e-13)


def test_predict_to_interpolates_the_sample() -> None:
    rng = np.random.default_rng(SEED)
    x, p0 = random_state(rng), random_spd(rng)
    a, b = make_filter(x, p0, 0.0), make_filter(x, p0, 0.0)
    a.predict_to(0.002, 0.005, W1, F1)
    b.predict(0.002, 0.6 * W0 + 0.4 * W1, 0.6 * F0 + 0.4 * F1)
    np.testing.assert_allclose(a.x.as_vector(), b.x.as_vector(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-14, atol=1e-20)
    before = a.x.as_vector().copy()
    a.predict_to(0.001, 0.005, W1, F1)  # in the past: nothing happens
    np.testing.assert_array_equal(a.x.as_vector(), before)


# ---------------------------------------------------------------- Monte Carlo consistency of P

MC_IMU = ImuConfig(
    accelerometer_noise_density=0.02, accelerometer_random_walk=0.005,
    gyroscope_noise_density=0.005, gyroscope_random_walk=5e-4, rate_hz=200.0,
)
MC_P0 = np.diag(np.r_[np.full(3, 0.01**2), np.full(3, 5e-3**2), np.full(3, 0.01**2),
                      np.full(3, 0.02**2), np.full(3, 2e-3**2)])


def _monte_carlo(n_runs: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors (runs, 2, 15) at 1 s and 2 s and the filter's diag(P) there (runs, 2, 15); full P at 2 s."""
    ds = constant_rate(omega_B=(0.3, -0.2, 0.5), v_W=(1.0, -0.5, 0.2), duration_s=2.0, rate_hz=MC_IMU.rate_hz)
    tr, imu = ds.truth, ds.imu
    t = imu.t_s
    n, dt = len(t), 1.0 / MC_IMU.rate_hz
    checks = [int(round(1.0 * MC_IMU.rate_hz)), n - 1]
    r_true = quats_to_rots(tr.q_WB)
    rng = np.random.default_rng(seed)
    errs = np.empty((n_runs, 2, 15))
    pdiag = np.empty((n_runs, 2, 15))
    p_last = np.empty((n_runs, 15, 15))
    chol = np.linalg.cholesky(MC_P0)
    for run in range(n_runs):
        dx0 = chol @ rng.normal(size=15)
        b_a = dx0[Idx.ba] + np.cumsum(np.r_[np.zeros((1, 3)), MC_IMU.accelerometer_random_walk * np.sqrt(dt)
                                            * rng.normal(size=(n - 1, 3))], axis=0)
        b_g = dx0[Idx.bg] + np.cumsum(np.r_[np.zeros((1, 3)), MC_IMU.gyroscope_random_walk * np.sqrt(dt)
                                            * rng.normal(size=(n - 1, 3))], axis=0)
        gyro = imu.gyro_rad_s + b_g + MC_IMU.gyroscope_noise_density / np.sqrt(dt) * rng.normal(size=(n, 3))
        acc = imu.acc_m_s2 + b_a + MC_IMU.accelerometer_noise_density / np.sqrt(dt) * rng.normal(size=(n, 3))
        # nominal = truth minus the initial error: R_true = R_nom Exp(dtheta)
        x0 = NominalState(
            tr.p_WB[0] - dx0[Idx.p], quat_normalize(_quat_of(r_true[0] @ so3_exp(-dx0[Idx.theta]))),
            tr.v_WB[0] - dx0[Idx.v], np.zeros(3), np.zeros(3),
        )
        kf = Eskf(x0, MC_P0, float(t[0]), gyro[0], acc[0], imu=MC_IMU, gravity_m_s2=9.81)
        out = kf.predict_batch(t[1:], gyro[1:], acc[1:])
        for c, k in enumerate(checks):
            r_nom = quat_to_rot(out["q"][k - 1])
            errs[run, c] = np.concatenate([
                tr.p_WB[k] - out["p"][k - 1], so3_log(r_nom.T @ r_true[k]), tr.v_WB[k] - out["v"][k - 1],
                b_a[k], b_g[k],
            ])
            pdiag[run, c] = out["P_diag"][k - 1]
        p_last[run] = kf.P
    return errs, pdiag, p_last


def _quat_of(r: np.ndarray) -> np.ndarray:
    from uavpose.geometry import rot_to_quat

    return rot_to_quat(r)


def test_monte_carlo_error_covariance_matches_P() -> None:
    """200 noisy realizations (white + bias random walk with the filter's own densities, initial
    errors drawn from P0), 2 s at 200 Hz along a rotating constant-velocity motion.

    Per diagonal entry, mean(e^2 / P_ii) over N runs is chi2(N)/N if P is right; bounds at a
    family-wise 1% (Bonferroni over 30 entries). Also the NEES of (p, theta, v) at 2 s."""
    n_runs = 200
    errs, pdiag, p_last = _monte_carlo(n_runs, seed=SEED)
    ratio = (errs**2 / pdiag).mean(axis=0)  # (2, 15)
    alpha = 0.01 / ratio.size
    lo, hi = chi2.ppf(alpha / 2, n_runs) / n_runs, chi2.ppf(1 - alpha / 2, n_runs) / n_runs
    assert (ratio > lo).all() and (ratio < hi).all(), f"ratios {np.round(ratio, 2)} outside [{lo:.2f}, {hi:.2f}]"
    # measured: ratios 0.81-1.22 within [0.68, 1.40]; with Q_d = 0 in the filter the attitude ratios
    # are 1.8-2.5 (this test fails), so the white-noise part of Q_d is exercised.
    sel = np.r_[0:9]
    nees = np.array([e[sel] @ np.linalg.solve(p[np.ix_(sel, sel)], e[sel]) for e, p in zip(errs[:, 1], p_last)])
    lo9, hi9 = chi2.ppf(0.005, 9 * n_runs) / n_runs, chi2.ppf(0.995, 9 * n_runs) / n_runs
    assert lo9 < nees.mean() < hi9, f"mean NEES {nees.mean():.2f} outside [{lo9:.2f}, {hi9:.2f}]"


# ---------------------------------------------------------------- the one update

def _update_setup(seed: int = SEED) -> tuple[Eskf, np.ndarray, np.ndarray, np.random.Generator]:
    rng = np.random.default_rng(seed)
    kf = make_filter(random_state(rng), random_spd(rng), 0.0)
    H = rng.normal(size=(4, 15))
    R = np.diag(rng.uniform(0.01, 0.05, size=4))
    return kf, H, R, rng


def _snapshot(kf: Eskf) -> tuple:
    return (kf.x.as_vector().copy(), kf.P.copy(), kf.t_s, kf.gyro_rad_s.copy(), kf.acc_m_s2.copy(),
            kf.prev.dtheta.copy(), kf.prev.dv.copy(), kf.imu_gaps)


def _assert_unchanged(kf: Eskf, snap: tuple) -> None:
    now = _snapshot(kf)
    for a, b in zip(now, snap):
        np.testing.assert_array_equal(a, b)


def test_update_joseph_equals_standard_form_then_inject_and_reset() -> None:
    kf, H, R, rng = _update_setup()
    P, x = kf.P.copy(), kf.x
    S = H @ P @ H.T + R
    r = 0.3 * np.linalg.cholesky(S) @ rng.normal(size=4)  # a typical innovation
    K = P @ H.T @ np.linalg.inv(S)
    standard = (np.eye(15) - K @ H) @ P
    ikh = np.eye(15) - K @ H
    joseph = ikh @ P @ ikh.T + K @ R @ K.T
    assert np.abs(joseph - standard).max() < 1e-12 * np.abs(P).max()
    dx = K @ r
    J = reset_jacobian(dx[Idx.theta])
    rec = kf.update(r, H, R, kind="test")
    assert rec.accepted and kf.counts["test"]["accepted"] == 1 and kf.counts["test"]["gated"] == 0
    np.testing.assert_allclose(rec.nis, r @ np.linalg.solve(S, r), rtol=1e-10)
    np.testing.assert_allclose(kf.P, J @ standard @ J.T, rtol=0, atol=1e-12 * np.abs(P).max())
    np.testing.assert_allclose(kf.P, kf.P.T, rtol=0, atol=0)
    np.testing.assert_allclose(kf.x.as_vector(), inject(x, dx).as_vector(), rtol=0, atol=1e-14)
    assert abs(np.linalg.norm(kf.x.q_WB) - 1.0) < 1e-15


@pytest.mark.parametrize("factor, accepted", [(0.99, True), (1.01, False)])
def test_gate_threshold_is_the_chi2_quantile(factor: float, accepted: bool) -> None:
    kf, H, R, rng = _update_setup()
    S = H @ kf.P @ H.T + R
    u = rng.normal(size=4)
    gate = chi2.ppf(kf.gate_probability, 4)
    r = u * np.sqrt(factor * gate / (u @ np.linalg.solve(S, u)))
    snap = _snapshot(kf)
    rec = kf.update(r, H, R, kind="vo")
    assert rec.accepted is accepted
    assert (kf.counts["vo"]["accepted"], kf.counts["vo"]["gated"]) == ((1, 0) if accepted else (0, 1))
    if not accepted:
        _assert_unchanged(kf, snap)


def test_huge_residual_is_gated_and_state_untouched_unless_gating_off() -> None:
    kf, H, R, _ = _update_setup()
    snap = _snapshot(kf)
    rec = kf.update(np.full(4, 1e3), H, R, kind="range")
    assert not rec.accepted and rec.nis > 1e4
    assert kf.counts["range"]["gated"] == 1 and kf.counts["range"]["accepted"] == 0
    kept = kf.innovations[-1]  # the same record, without S (its history is kept lean)
    assert (kept.kind, kept.t_s, kept.nis, kept.accepted, kept.S) == (rec.kind, rec.t_s, rec.nis, rec.accepted, None)
    assert kept.r is rec.r and rec.S.shape == (4, 4)
    _assert_unchanged(kf, snap)
    kf.update(np.full(4, 1e-3), H, R, kind="mag")  # counted per kind
    assert kf.counts["mag"]["accepted"] == 1 and kf.counts["range"]["accepted"] == 0
    rec = kf.update(np.full(4, 1e3), H, R, kind="range", gate=False)
    assert rec.accepted and kf.counts["range"]["accepted"] == 1


@pytest.mark.parametrize("which", ["r", "H", "R"])
@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_inputs_refused_state_unchanged(which: str, bad: float) -> None:
    kf, H, R, _ = _update_setup()
    r = np.full(4, 0.01)
    args = {"r": r.copy(), "H": H.copy(), "R": R.copy()}
    args[which].flat[1] = bad
    snap = _snapshot(kf)
    with pytest.raises(FilterError, match=f"non-finite {which}"):
        kf.update(args["r"], args["H"], args["R"], kind="vo")
    _assert_unchanged(kf, snap)
    assert "vo" not in kf.counts or (kf.counts["vo"]["accepted"], kf.counts["vo"]["gated"]) == (0, 0)


def test_non_positive_definite_S_refused_state_unchanged() -> None:
    kf, H, R, _ = _update_setup()
    big = 10.0 * np.abs(H @ kf.P @ H.T).max()
    snap = _snapshot(kf)
    with pytest.raises(FilterError, match="not positive definite"):
        kf.update(np.full(4, 0.01), H, -big * np.eye(4), kind="vo")
    _assert_unchanged(kf, snap)


def test_shape_mismatch_refused() -> None:
    kf, H, R, _ = _update_setup()
    snap = _snapshot(kf)
    with pytest.raises(FilterError, match="shapes"):
        kf.update(np.zeros(3), H, R, kind="vo")
    _assert_unchanged(kf, snap)


# ---------------------------------------------------------------- the module's names


def test_names_that_moved_are_still_importable_from_eskf() -> None:
    """Code outside filter/ imports these from uavpose.filter.eskf; they live in state,
    propagation and augmented now."""
    from uavpose.filter import augmented, eskf, propagation, state

    for name in ("Idx", "NominalState", "inject", "reset_jacobian", "check_unit_quaternion"):
        assert getattr(eskf, name) is getattr(state, name)
    for name in ("error_jacobians", "noise_psd", "discretize", "covariance_step"):
        assert getattr(eskf, name) is getattr(propagation, name)
    assert eskf.AugBlock is augmented.AugBlock
    assert eskf.Innovation(kind="x", t_s=0.0, r=np.zeros(2), S=np.eye(2), nis=0.0, accepted=True).dof == 2
    recs = [eskf.Innovation(kind=k, t_s=0.0, r=np.zeros(1), S=np.eye(1), nis=0.0, accepted=a)
            for k, a in (("vo", True), ("range", False), ("vo", False), ("vo", True))]
    assert eskf.update_counts(recs) == {"vo": {"accepted": 2, "gated": 1}, "range": {"accepted": 0, "gated": 1}}
    assert list(eskf.update_counts(recs)) == ["vo", "range"]  # in the order they first occur


# ---------------------------------------------------------------- predict input contract


@pytest.mark.parametrize("field", ["gyro_rad_s", "acc_m_s2"])
def test_nan_sample_in_predict_is_input_error_naming_field(field: str) -> None:
    kf, _, _, _ = _update_setup()
    kf.predict(0.005, W1, F1)
    snap = _snapshot(kf)
    gyro, acc = W0.copy(), F0.copy()
    (gyro if field == "gyro_rad_s" else acc)[2] = np.nan
    with pytest.raises(InputError, match=field):
        kf.predict(0.010, gyro, acc)
    _assert_unchanged(kf, snap)


def test_nan_sample_in_predict_batch_is_input_error_state_unchanged() -> None:
    kf, _, _, _ = _update_setup()
    t = 0.005 * np.arange(1, 11)
    gyro, acc = np.tile(W0, (10, 1)), np.tile(F0, (10, 1))
    acc[7, 0] = np.nan
    snap = _snapshot(kf)
    with pytest.raises(InputError, match="non-finite"):
        kf.predict_batch(t, gyro, acc)
    _assert_unchanged(kf, snap)


@pytest.mark.parametrize("dt", [0.0, -0.001])
def test_zero_or_backwards_dt_is_input_error_state_unchanged(dt: float) -> None:
    kf, _, _, _ = _update_setup()
    kf.predict(0.005, W1, F1)
    snap = _snapshot(kf)
    with pytest.raises(InputError, match="positive"):
        kf.predict(0.005 + dt, W0, F0)
    _assert_unchanged(kf, snap)
    t = np.array([0.010, 0.015, 0.015 + dt, 0.02])
    with pytest.raises(InputError, match="positive"):
        kf.predict_batch(t, np.tile(W0, (4, 1)), np.tile(F0, (4, 1)))
    _assert_unchanged(kf, snap)


def test_non_unit_quaternion_in_initial_state_is_input_error() -> None:
    rng = np.random.default_rng(SEED)
    x = random_state(rng)
    bad = NominalState(x.p_WB, 1.01 * x.q_WB, x.v_WB, x.b_a, x.b_g)
    with pytest.raises(InputError, match="state.q_WB"):
        make_filter(bad, np.eye(15), 0.0)
    nan_q = NominalState(x.p_WB, np.array([np.nan, 0, 0, 0]), x.v_WB, x.b_a, x.b_g)
    with pytest.raises(InputError, match="state.q_WB"):
        make_filter(nan_q, np.eye(15), 0.0)
    with pytest.raises(FilterError):
        make_filter(x, np.full((15, 15), np.nan), 0.0)


def test_gap_longer_than_max_gap_is_counted() -> None:
    imu = ImuConfig(rate_hz=200.0, max_gap_periods=4.0)  # max gap 0.02 s
    kf = make_filter(random_state(np.random.default_rng(SEED)), 1e-4 * np.eye(15), 0.0, imu)
    kf.predict(0.005, W0, F0)
    kf.predict(0.020, W0, F0)  # 0.015 s: not a gap
    assert kf.imu_gaps == 0
    kf.predict(0.060, W0, F0)  # 0.04 s: a gap, still propagated
    assert kf.imu_gaps == 1 and kf.t_s == 0.060
    kf.predict_batch(np.array([0.065, 0.2, 0.205, 0.3]), np.tile(W0, (4, 1)), np.tile(F0, (4, 1)))
    assert kf.imu_gaps == 3


def test_a_covariance_that_is_not_positive_semidefinite_is_repaired_and_counted() -> None:
    from .filter_helpers import make_filter, random_imu, random_spd, random_state

    rng = np.random.default_rng(31)
    kf = make_filter(random_state(rng), random_spd(rng), 1.0)
    t, gyro, acc = random_imu(rng, 20, 1.0)
    kf.predict_batch(t[:10], gyro[:10], acc[:10])
    assert kf.covariance_repairs == 0  # a healthy prediction is left as it is
    w, V = np.linalg.eigh(kf.P)
    w[0] = -1e-3 * w[-1]  # what rounding or a bad update could leave behind
    kf.P = (V * w) @ V.T
    kf.predict_batch(t[10:], gyro[10:], acc[10:])
    assert kf.covariance_repairs == 1
    assert np.linalg.eigvalsh(kf.P)[0] >= -1e-12 * np.abs(kf.P).max() and np.allclose(kf.P, kf.P.T)
