"""The 15-state ESKF (DESIGN.md section 3): F, G, Phi and the reset Jacobian against numeric
derivatives on the manifold, the batch kernel against the reference path, a Monte Carlo check
of the propagated covariance, and the one update routine's contract."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from uavpose.config import ImuConfig
from uavpose.errors import FilterError, InputError
from uavpose.filter.eskf import (
    Eskf,
    Idx,
    NominalState,
    discretize,
    error_jacobians,
    inject,
    noise_psd,
    reset_jacobian,
)
from uavpose.geometry import quat_normalize, quat_to_rot, quats_to_rots, right_jacobian, so3_exp, so3_log
from uavpose.filter.ins import Increments, InsState, ins_step
from uavpose.sim.trajectory import constant_rate

G_W = np.array([0.0, 0.0, -9.81])
SEED = 31


def _state(rng: np.random.Generator) -> NominalState:
    return NominalState(
        rng.normal(size=3), quat_normalize(rng.normal(size=4)), rng.normal(size=3),
        0.1 * rng.normal(size=3), 0.02 * rng.normal(size=3),
    )


def _error(true: NominalState, nom: NominalState) -> np.ndarray:
    """The error state of ``true`` w.r.t. ``nom``: additive, attitude local (DESIGN.md section 2)."""
    return np.concatenate([
        true.p_WB - nom.p_WB,
        so3_log(quat_to_rot(nom.q_WB).T @ quat_to_rot(true.q_WB)),
        true.v_WB - nom.v_WB,
        true.b_a - nom.b_a,
        true.b_g - nom.b_g,
    ])


def _random_spd(rng: np.random.Generator, n: int = 15, scale: float = 1e-2) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T / n + 0.1 * np.eye(n))


# ---------------------------------------------------------------- F, G, Phi on the manifold

W0 = np.array([0.4, -0.7, 0.9])
W1 = W0 + np.array([0.05, 0.02, -0.03])
F0 = np.array([1.5, -2.0, 9.0])
F1 = F0 + np.array([0.1, -0.05, 0.2])


def _one_step(s: NominalState, dt: float, n: np.ndarray | None = None) -> NominalState:
    """One mechanization step of a state with its own biases, under noise ``n = [n_a, n_ba, n_g, n_bg]``
    held over the step: ``omega = omega_m - b_g - n_g``, ``b <- b + n_b dt``."""
    n = np.zeros(12) if n is None else n
    na, nba, ng, nbg = n[0:3], n[3:6], n[6:9], n[9:12]
    ins, _ = ins_step(InsState(s.p_WB, s.q_WB, s.v_WB), Increments.zero(), W0 - s.b_g - ng, F0 - s.b_a - na,
                      W1 - s.b_g - ng, F1 - s.b_a - na, dt, G_W)
    return NominalState(ins.p_WB, ins.q_WB, ins.v_WB, s.b_a + nba * dt, s.b_g + nbg * dt)


def _numeric_phi(x: NominalState, dt: float, eps: float = 1e-6) -> np.ndarray:
    """Jacobian of the one-step error map dx -> error(step(inject(x, dx)), step(x)), central differences."""
    xn = _one_step(x, dt)
    j = np.empty((15, 15))
    for i in range(15):
        e = np.zeros(15)
        e[i] = eps
        j[:, i] = (_error(_one_step(inject(x, e), dt), xn) - _error(_one_step(inject(x, -e), dt), xn)) / (2 * eps)
    return j


def _numeric_g(x: NominalState, dt: float, eps: float = 1e-6) -> np.ndarray:
    xn = _one_step(x, dt)
    j = np.empty((15, 12))
    for i in range(12):
        e = np.zeros(12)
        e[i] = eps
        j[:, i] = (_error(_one_step(x, dt, e), xn) - _error(_one_step(x, dt, -e), xn)) / (2 * eps)
    return j


def _filter_matrices(x: NominalState, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    f, g = error_jacobians(x.q_WB, 0.5 * (W0 + W1) - x.b_g, 0.5 * (F0 + F1) - x.b_a)
    phi, _ = discretize(f, g, noise_psd(ImuConfig()), dt)
    return f, g, phi


@pytest.mark.parametrize("dt", [0.01, 0.005, 0.0025])
def test_phi_matches_numeric_one_step_jacobian(dt: float) -> None:
    """Phi of (P25) vs the numeric Jacobian of one mechanization step on the manifold.

    Measured (these rates and forces): the velocity rows differ by 4.49 dt^2 (F uses the attitude
    at the start of the step, DESIGN.md 3.2; the attitude turns by omega dt within it), the other
    rows by at most ~45 dt^3. A wrong sign or block in F would show at first order (~|F_ij| dt)."""
    x = _state(np.random.default_rng(SEED))
    f, _, phi = _filter_matrices(x, dt)
    jn = _numeric_phi(x, dt)
    w_hat, f_hat = np.linalg.norm(0.5 * (W0 + W1) - x.b_g), np.linalg.norm(0.5 * (F0 + F1) - x.b_a)
    d = np.abs(jn - phi)
    assert d[Idx.v].max() < 0.6 * w_hat * f_hat * dt**2  # 0.6 ~ 1.2 x measured/(|w||f|)
    rows = np.r_[0:6, 9:15]
    assert d[rows].max() < 60.0 * dt**3
    # the first-order part alone is right too, and the test does see a wrong block
    assert np.abs(jn - np.eye(15) - f * dt).max() < 0.6 * w_hat * f_hat * dt**2
    bad = f.copy()
    bad[Idx.v, Idx.theta] *= -1.0
    phi_bad, _ = discretize(bad, np.zeros((15, 12)), np.zeros((12, 12)), dt)
    assert np.abs(jn - phi_bad).max() > 10 * d.max()


def test_phi_error_is_second_order_in_dt() -> None:
    x = _state(np.random.default_rng(SEED + 1))
    errs = [np.abs(_numeric_phi(x, dt) - _filter_matrices(x, dt)[2]).max() for dt in (0.008, 0.004)]
    assert 3.6 < errs[0] / errs[1] < 4.4


@pytest.mark.parametrize("dt", [0.01, 0.005])
def test_g_matches_numeric_noise_response(dt: float) -> None:
    """Noise held over one step changes the error by G n dt (to O(dt^2); measured 4.0 dt^2)."""
    x = _state(np.random.default_rng(SEED))
    _, g, _ = _filter_matrices(x, dt)
    gn = _numeric_g(x, dt)
    assert np.abs(gn - g * dt).max() < 5.0 * dt**2
    # the signs matter: -I for n_g on dtheta, -R for n_a on dv (DESIGN.md 3.1)
    assert np.abs(gn[Idx.theta, 6:9] + np.eye(3) * dt).max() < 5.0 * dt**2
    assert np.abs(gn[Idx.v, 0:3] + quat_to_rot(x.q_WB) * dt).max() < 5.0 * dt**2


def test_discretized_noise_is_symmetric_psd_and_first_order() -> None:
    x = _state(np.random.default_rng(SEED))
    f, g = error_jacobians(x.q_WB, W0, F0)
    qc = noise_psd(ImuConfig())
    for dt in (0.005, 0.05):
        _, qd = discretize(f, g, qc, dt)
        np.testing.assert_allclose(qd, qd.T, rtol=0, atol=1e-20)
        assert np.linalg.eigvalsh(qd).min() > -1e-18
        ref = g @ qc @ g.T * dt
        assert np.abs(qd - ref).max() < 2.0 * dt * np.abs(f).max() * np.abs(ref).max()


# ---------------------------------------------------------------- reset Jacobian


@pytest.mark.parametrize("angle", [0.0, 0.005, 0.02, 0.05])
def test_reset_jacobian_against_numeric_reset_map(angle: float) -> None:
    """After injecting dx_hat, a small extra error e becomes error(inject(x, dx_hat + e), inject(x, dx_hat))
    = J e to O(|dtheta|^2): J = I - [dtheta x]/2 (DESIGN.md 3.3 step 5)."""
    rng = np.random.default_rng(SEED)
    x = _state(rng)
    dx = 0.1 * rng.normal(size=15)
    dx[Idx.theta] = angle * np.array([0.6, -0.8, 0.0])
    base = inject(x, dx)
    eps = 1e-6
    jn = np.empty((15, 15))
    for i in range(15):
        e = np.zeros(15)
        e[i] = eps
        jn[:, i] = (_error(inject(x, dx + e), base) - _error(inject(x, dx - e), base)) / (2 * eps)
    j = reset_jacobian(dx[Idx.theta])
    assert np.abs(jn - j).max() < angle**2 / 6.0 + 1e-8
    np.testing.assert_allclose(jn[Idx.theta, Idx.theta], right_jacobian(dx[Idx.theta]), rtol=0, atol=1e-8)
    if angle > 0:  # the reset is not the identity, and its sign is checked
        assert np.abs(jn - np.eye(15)).max() > 0.3 * angle  # entries 0.5 * 0.8 * angle
        assert np.abs(jn - reset_jacobian(-dx[Idx.theta])).max() > 0.7 * angle


# ---------------------------------------------------------------- predict_batch == predict


def _filter(x: NominalState, p0: np.ndarray, t0: float, imu: ImuConfig | None = None) -> Eskf:
    return Eskf(x, p0, t0, W0.copy(), F0.copy(), imu=imu or ImuConfig())


def _random_imu(rng: np.random.Generator, n: int, t0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dts = rng.uniform(0.002, 0.008, size=n)
    dts[n // 3] = 0.05  # one gap longer than imu.max_gap (4 periods = 0.02 s)
    t = t0 + np.cumsum(dts)
    gyro = W0 + 0.3 * rng.normal(size=(n, 3))
    acc = F0 + 1.0 * rng.normal(size=(n, 3))
    return t, gyro, acc


def test_predict_batch_equals_repeated_predict() -> None:
    rng = np.random.default_rng(SEED)
    x, p0 = _state(rng), _random_spd(rng)
    t, gyro, acc = _random_imu(rng, 300, 1.0)
    a, b = _filter(x, p0, 1.0), _filter(x, p0, 1.0)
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
    x, p0 = _state(rng), _random_spd(rng)
    a, b = _filter(x, p0, 0.0), _filter(x, p0, 0.0)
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
    kf = _filter(_state(rng), _random_spd(rng), 0.0)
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
    assert rec.accepted and kf.counts["test"].accepted == 1 and kf.counts["test"].gated == 0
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
    assert (kf.counts["vo"].accepted, kf.counts["vo"].gated) == ((1, 0) if accepted else (0, 1))
    if not accepted:
        _assert_unchanged(kf, snap)


def test_huge_residual_is_gated_and_state_untouched_unless_gating_off() -> None:
    kf, H, R, _ = _update_setup()
    snap = _snapshot(kf)
    rec = kf.update(np.full(4, 1e3), H, R, kind="range")
    assert not rec.accepted and rec.nis > 1e4
    assert kf.counts["range"].gated == 1 and kf.counts["range"].accepted == 0
    assert kf.innovations[-1] is rec
    _assert_unchanged(kf, snap)
    kf.update(np.full(4, 1e-3), H, R, kind="mag")  # counted per kind
    assert kf.counts["mag"].accepted == 1 and kf.counts["range"].accepted == 0
    rec = kf.update(np.full(4, 1e3), H, R, kind="range", gate=False)
    assert rec.accepted and kf.counts["range"].accepted == 1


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
    assert "vo" not in kf.counts or (kf.counts["vo"].accepted, kf.counts["vo"].gated) == (0, 0)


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
    x = _state(rng)
    bad = NominalState(x.p_WB, 1.01 * x.q_WB, x.v_WB, x.b_a, x.b_g)
    with pytest.raises(InputError, match="state.q_WB"):
        _filter(bad, np.eye(15), 0.0)
    nan_q = NominalState(x.p_WB, np.array([np.nan, 0, 0, 0]), x.v_WB, x.b_a, x.b_g)
    with pytest.raises(InputError, match="state.q_WB"):
        _filter(nan_q, np.eye(15), 0.0)
    with pytest.raises(FilterError):
        _filter(x, np.full((15, 15), np.nan), 0.0)


def test_gap_longer_than_max_gap_is_counted() -> None:
    imu = ImuConfig(rate_hz=200.0, max_gap_periods=4.0)  # max gap 0.02 s
    kf = _filter(_state(np.random.default_rng(SEED)), 1e-4 * np.eye(15), 0.0, imu)
    kf.predict(0.005, W0, F0)
    kf.predict(0.020, W0, F0)  # 0.015 s: not a gap
    assert kf.imu_gaps == 0
    kf.predict(0.060, W0, F0)  # 0.04 s: a gap, still propagated
    assert kf.imu_gaps == 1 and kf.t_s == 0.060
    kf.predict_batch(np.array([0.065, 0.2, 0.205, 0.3]), np.tile(W0, (4, 1)), np.tile(F0, (4, 1)))
    assert kf.imu_gaps == 3


# ---------------------------------------------------------------- augmented states


def _augmented(rng: np.random.Generator) -> Eskf:
    x, p0 = _state(rng), _random_spd(rng)
    kf = _filter(x, p0, 1.0)
    J = np.zeros((3, 15))
    J[:, 3:6] = quat_to_rot(x.q_WB).T  # a clone of the attitude error, rotated
    kf.augment("rot", "rot", np.eye(3), J, np.zeros((3, 3)), q_psd=1e-6)
    kf.augment("gm", "vec", np.array([0.3, -0.2, 0.1]), np.zeros((3, 18)), np.eye(3) * 0.04, markov=(np.array([0.5, 0.2, 1.0]), 30.0))
    return kf


def test_augment_clones_with_the_cross_covariance() -> None:
    rng = np.random.default_rng(SEED)
    kf = _augmented(rng)
    R = quat_to_rot(kf.x.q_WB)
    P = kf.P
    assert P.shape == (21, 21)
    np.testing.assert_allclose(P[15:18, 15:18], R.T @ P[3:6, 3:6] @ R, atol=1e-15)
    np.testing.assert_allclose(P[15:18, :15], R.T @ P[3:6, :15], atol=1e-15)
    np.testing.assert_allclose(P[18:21, 18:21], 0.04 * np.eye(3), atol=1e-15)
    np.testing.assert_array_equal(P[18:21, :18], 0.0)
    with pytest.raises(FilterError, match="state.gm"):
        kf.augment("gm", "vec", np.zeros(3), np.zeros((3, 21)), np.zeros((3, 3)))
    snap = kf.P.copy()
    with pytest.raises(FilterError, match="do not fit"):
        kf.augment("other", "vec", np.zeros(3), np.zeros((3, 15)), np.zeros((3, 3)))
    np.testing.assert_array_equal(kf.P, snap)


def test_predict_batch_equals_repeated_predict_with_augmented_states() -> None:
    rng = np.random.default_rng(SEED + 1)
    a, b = _augmented(rng), None
    b = _augmented(np.random.default_rng(SEED + 1))
    t, gyro, acc = _random_imu(rng, 200, 1.0)
    a.predict_batch(t, gyro, acc)
    for k in range(len(t)):
        b.predict(t[k], gyro[k], acc[k])
    np.testing.assert_allclose(a.x.as_vector(), b.x.as_vector(), rtol=1e-12, atol=1e-13)
    assert np.abs(a.P - b.P).max() <= 1e-11 * np.abs(b.P).max()
    np.testing.assert_allclose(a.aug_x["gm"], b.aug_x["gm"], rtol=1e-12)


def test_gauss_markov_block_decays_with_distance_and_random_walk_grows_with_time() -> None:
    rng = np.random.default_rng(SEED + 2)
    kf = _augmented(rng)
    P0, gm0 = kf.P.copy(), kf.aug_x["gm"].copy()
    d = 12.0  # metres travelled, 3 s
    P = kf._advance_augmented(kf.P.copy(), 3.0, d)
    a = np.exp(-d / 30.0)
    sig = np.array([0.5, 0.2, 1.0])
    np.testing.assert_allclose(np.diag(P)[18:21], a * a * 0.04 + sig**2 * (1 - a * a), rtol=1e-12)
    np.testing.assert_allclose(P[:15, 18:21], a * P0[:15, 18:21], atol=1e-15)
    np.testing.assert_allclose(np.diag(P)[15:18], np.diag(P0)[15:18] + 3e-6, rtol=1e-12)
    np.testing.assert_allclose(kf.aug_x["gm"], a * gm0, rtol=1e-12)
    P = kf._advance_augmented(P, 1.0, 0.0)  # hovering: the VO error holds
    np.testing.assert_allclose(kf.aug_x["gm"], a * gm0, rtol=1e-12)


def test_update_injects_augmented_states_and_drop_marginalizes() -> None:
    rng = np.random.default_rng(SEED + 3)
    kf = _augmented(rng)
    H = np.zeros((6, 21))
    H[0:3, 15:18] = np.eye(3)  # observe the rotation block ...
    H[3:6, 18:21] = np.eye(3)  # ... and the Gauss-Markov block
    r = np.array([1e-3, -2e-3, 5e-4, 0.01, 0.0, -0.02])
    gm0 = kf.aug_x["gm"].copy()
    rec = kf.update(r, H, np.eye(6) * 1e-4, kind="aug")
    assert rec.accepted
    dx_rot = so3_log(kf.aug_x["rot"])
    assert np.linalg.norm(dx_rot) > 0 and np.allclose(kf.aug_x["rot"].T @ kf.aug_x["rot"], np.eye(3))
    assert not np.allclose(kf.aug_x["gm"], gm0)
    # a core-only model (15 columns) is padded with zeros
    kf.update(np.array([0.0]), np.eye(15)[:1], np.eye(1), kind="core")
    kf.drop_augmented()
    assert kf.P.shape == (15, 15) and kf.aug == [] and kf.aug_x == {}


def test_second_order_markov_block_keeps_its_stationary_covariance_and_composes() -> None:
    from uavpose.filter.eskf import _markov_transition

    sigma, L = np.array([0.5, 0.2, 1.0]), 30.0
    A, Pinf = _markov_transition(2, sigma, L, 7.0)
    A2, _ = _markov_transition(2, sigma, L, 3.5)
    np.testing.assert_allclose(A2 @ A2, A, atol=1e-14)  # 3.5 m twice is 7 m
    Q = Pinf - A @ Pinf @ A.T
    np.testing.assert_allclose(A @ Pinf @ A.T + Q, Pinf, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    # from rest the position part grows smoothly: over a short distance ~ (s/L)^3, not s/L
    kf = _filter(_state(np.random.default_rng(SEED)), _random_spd(np.random.default_rng(SEED)), 1.0)
    kf.augment("e", "vec", np.zeros(6), np.zeros((6, 15)), np.zeros((6, 6)), markov=(sigma, L), markov_order=2)
    P = kf._advance_augmented(kf.P.copy(), 1.0, 0.3)
    var_e = np.diag(P)[15:18]
    assert np.all(var_e < 1e-3 * sigma**2 * 0.3 / L)
    snap = kf.P.copy()
    with pytest.raises(FilterError, match="order 2"):
        kf.augment("bad", "vec", np.zeros(5), np.zeros((5, 21)), np.zeros((5, 5)), markov=(sigma, L), markov_order=2)
    np.testing.assert_array_equal(kf.P, snap)  # refused before anything changed
    assert [b.name for b in kf.aug] == ["e"]


def test_path_scale_block_sums_the_relative_error_of_each_step() -> None:
    """psi <- psi + l dp (the scale of each increment, a VO's scale drift); its covariance over a
    step is the integrated random walk's: q [[dp dp^T dt/3, dp dt/2], [., dt]] after the transition."""
    rng = np.random.default_rng(SEED + 7)
    kf = _filter(_state(rng), _random_spd(rng), 1.0)
    q = 4e-6
    kf.augment("scale", "vec", np.array([0.1, 0.0, -0.2, 0.01]), np.zeros((4, 15)), np.diag([0.0, 0.0, 0.0, 1e-4]), q, path_scale=True)
    P0 = kf.P.copy()
    d = np.array([3.0, -1.0, 0.5])
    P = kf._advance_augmented(kf.P.copy(), 2.0, float(np.linalg.norm(d)), d)
    np.testing.assert_allclose(kf.aug_x["scale"], [0.1 + 0.01 * 3.0, -0.01, -0.2 + 0.005, 0.01], rtol=1e-12)
    A = np.eye(4)
    A[:3, 3] = d
    Q = q * 2.0 * np.block([[np.outer(d, d) / 3.0, d[:, None] / 2.0], [d[None, :] / 2.0, np.ones((1, 1))]])
    np.testing.assert_allclose(P[15:, 15:], A @ P0[15:, 15:] @ A.T + Q, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(P[:15, 15:], P0[:15, 15:] @ A.T, atol=1e-15)
    P = kf._advance_augmented(P, 1.0, 0.0, np.zeros(3))  # hovering: psi holds, l still walks
    np.testing.assert_allclose(np.diag(P)[15:18], np.diag(A @ P0[15:, 15:] @ A.T + Q)[:3], rtol=1e-12)
    with pytest.raises(FilterError, match="path-scale"):
        kf.augment("bad", "vec", np.zeros(3), np.zeros((3, 19)), np.zeros((3, 3)), q, path_scale=True)


def test_horizontal_markov_block_moves_with_horizontal_travel_only() -> None:
    """markov_horizontal: the block decays and gains noise over the horizontal distance (a VO's
    along-track error: still in a vertical climb); a 2-component block takes a 2x2 noise frame
    that may shape the noise (here all of it along one direction)."""
    rng = np.random.default_rng(SEED + 9)
    kf = _filter(_state(rng), _random_spd(rng), 1.0)
    sigma, L = np.array([0.8, 0.8]), 13.0
    kf.augment("trk", "vec", np.array([0.2, -0.1, 0.0, 0.0]), np.zeros((4, 15)), np.zeros((4, 4)), markov=(sigma, L),
               markov_order=2, markov_horizontal=True)
    u = np.array([0.6, 0.8])
    kf.set_markov_frame("trk", np.column_stack([u, np.zeros(2)]))
    x0, P0 = kf.aug_x["trk"].copy(), kf.P.copy()
    P = kf._advance_augmented(kf.P.copy(), 2.0, 1.4, np.array([0.0, 0.0, 1.4]), 0.0)  # climbing
    np.testing.assert_array_equal(kf.aug_x["trk"], x0)
    np.testing.assert_array_equal(P, P0)
    for _ in range(300):
        P = kf._advance_augmented(P, 1.0, 2.0, np.array([1.2, 1.6, 0.0]), 2.0)
    np.testing.assert_allclose(P[15:17, 15:17], 0.64 * np.outer(u, u), atol=1e-9)
    np.testing.assert_allclose(P[17:19, 17:19], 0.64 * np.outer(u, u) / L**2, atol=1e-11)
    with pytest.raises(FilterError, match="state.trk"):
        kf.set_markov_frame("trk", np.eye(3))


def test_markov_frame_turns_the_noise_not_the_state() -> None:
    """A Gauss-Markov block driven along the axes of M: after many correlation lengths its
    covariance is M diag(sigma^2) M^T (and sigma^2/L^2 likewise for the derivative)."""
    rng = np.random.default_rng(SEED + 8)
    kf = _filter(_state(rng), _random_spd(rng), 1.0)
    sigma = np.array([0.5, 0.2, 1.0])
    kf.augment("slow", "vec", np.zeros(6), np.zeros((6, 15)), np.zeros((6, 6)), markov=(sigma, 30.0), markov_order=2)
    M = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    kf.set_markov_frame("slow", M)
    P = kf.P.copy()
    for _ in range(200):
        P = kf._advance_augmented(P, 1.0, 5.0)
    np.testing.assert_allclose(P[15:18, 15:18], M @ np.diag(sigma**2) @ M.T, atol=1e-6)
    np.testing.assert_allclose(P[18:21, 18:21], M @ np.diag(sigma**2) @ M.T / 900.0, atol=1e-8)
    with pytest.raises(FilterError, match="state.other"):
        kf.set_markov_frame("other", M)
