"""Augmented states (uavpose.filter.augmented): cloning with the cross-covariance, each process
between updates, the noise frame, injection and marginalization; and the generic blocks give
exactly what Eskf.augment's arguments gave."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uavpose.errors import FilterError
from uavpose.filter.augmented import (
    Constant,
    GaussMarkov,
    PathScaleDrift,
    RandomWalk,
    Travel,
    advance_blocks,
    markov_transition,
)
from uavpose.filter.eskf import Eskf
from uavpose.geometry import quat_to_rot, so3_log

from .filter_helpers import SEED, make_filter, random_imu, random_spd, random_state


def _advance(kf: Eskf, P: np.ndarray, values: dict[str, np.ndarray], dt_s: float, dist_m: float,
             disp_W: np.ndarray = np.zeros(3), dist_h_m: float = 0.0) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    return advance_blocks(kf.aug, values, P, Travel(dt_s, dist_m, dist_h_m, disp_W))


def _augmented(rng: np.random.Generator) -> Eskf:
    x, p0 = random_state(rng), random_spd(rng)
    kf = make_filter(x, p0, 1.0)
    J = np.zeros((3, 15))
    J[:, 3:6] = quat_to_rot(x.q_WB).T  # a clone of the attitude error, rotated
    kf.add_block("rot", "rot", np.eye(3), J, np.zeros((3, 3)), RandomWalk(1e-6))
    kf.add_block("gm", "vec", np.array([0.3, -0.2, 0.1]), np.zeros((3, 18)), np.eye(3) * 0.04,
                 GaussMarkov(np.array([0.5, 0.2, 1.0]), 30.0, order=1, per="distance"))
    return kf


def test_add_block_clones_with_the_cross_covariance() -> None:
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
        kf.add_block("gm", "vec", np.zeros(3), np.zeros((3, 21)), np.zeros((3, 3)), Constant())
    snap = kf.P.copy()
    with pytest.raises(FilterError, match="do not fit"):
        kf.add_block("other", "vec", np.zeros(3), np.zeros((3, 15)), np.zeros((3, 3)), Constant())
    np.testing.assert_array_equal(kf.P, snap)


def test_predict_batch_equals_repeated_predict_with_augmented_states() -> None:
    rng = np.random.default_rng(SEED + 1)
    a, b = _augmented(rng), None
    b = _augmented(np.random.default_rng(SEED + 1))
    t, gyro, acc = random_imu(rng, 200, 1.0)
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
    P, x = _advance(kf, kf.P, kf.aug_x, 3.0, d)
    a = np.exp(-d / 30.0)
    sig = np.array([0.5, 0.2, 1.0])
    np.testing.assert_allclose(np.diag(P)[18:21], a * a * 0.04 + sig**2 * (1 - a * a), rtol=1e-12)
    np.testing.assert_allclose(P[:15, 18:21], a * P0[:15, 18:21], atol=1e-15)
    np.testing.assert_allclose(np.diag(P)[15:18], np.diag(P0)[15:18] + 3e-6, rtol=1e-12)
    np.testing.assert_allclose(x["gm"], a * gm0, rtol=1e-12)
    np.testing.assert_array_equal(kf.P, P0)  # a pure function: the filter's own P is untouched
    np.testing.assert_array_equal(kf.aug_x["gm"], gm0)
    P, x = _advance(kf, P, x, 1.0, 0.0)  # hovering: the VO error holds
    np.testing.assert_allclose(x["gm"], a * gm0, rtol=1e-12)


def test_gauss_markov_block_in_time_decays_with_time_alone() -> None:
    """per="time": the same process with s the time, whatever the body does."""
    rng = np.random.default_rng(SEED + 4)
    kf = make_filter(random_state(rng), random_spd(rng), 1.0)
    sig, L = np.array([0.5, 0.2, 1.0]), 20.0
    kf.add_block("gm", "vec", np.array([0.3, -0.2, 0.1]), np.zeros((3, 15)), np.eye(3) * 0.04,
                 GaussMarkov(sig, L, order=1, per="time"))
    P, x = _advance(kf, kf.P, kf.aug_x, 4.0, 0.0)  # hovering for 4 s
    a = np.exp(-4.0 / L)
    np.testing.assert_allclose(np.diag(P)[15:18], a * a * 0.04 + sig**2 * (1 - a * a), rtol=1e-12)
    np.testing.assert_allclose(x["gm"], a * np.array([0.3, -0.2, 0.1]), rtol=1e-12)
    P2, x2 = _advance(kf, kf.P, kf.aug_x, 4.0, 50.0, np.array([50.0, 0.0, 0.0]), 50.0)
    np.testing.assert_array_equal(P2, P)
    np.testing.assert_array_equal(x2["gm"], x["gm"])
    with pytest.raises(FilterError, match="'time', 'distance'"):
        kf.add_block("bad", "vec", np.zeros(3), np.zeros((3, 18)), np.zeros((3, 3)), GaussMarkov(sig, L, 1, "steps"))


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
    sigma, L = np.array([0.5, 0.2, 1.0]), 30.0
    A, Pinf = markov_transition(2, sigma, L, 7.0)
    A2, _ = markov_transition(2, sigma, L, 3.5)
    np.testing.assert_allclose(A2 @ A2, A, atol=1e-14)  # 3.5 m twice is 7 m
    Q = Pinf - A @ Pinf @ A.T
    np.testing.assert_allclose(A @ Pinf @ A.T + Q, Pinf, atol=1e-15)
    assert np.all(np.linalg.eigvalsh(Q) > 0)
    # from rest the position part grows smoothly: over a short distance ~ (s/L)^3, not s/L
    kf = make_filter(random_state(np.random.default_rng(SEED)), random_spd(np.random.default_rng(SEED)), 1.0)
    kf.add_block("e", "vec", np.zeros(6), np.zeros((6, 15)), np.zeros((6, 6)), GaussMarkov(sigma, L, order=2, per="distance"))
    P, _ = _advance(kf, kf.P, kf.aug_x, 1.0, 0.3)
    var_e = np.diag(P)[15:18]
    assert np.all(var_e < 1e-3 * sigma**2 * 0.3 / L)
    snap = kf.P.copy()
    with pytest.raises(FilterError, match="order 2"):
        kf.add_block("bad", "vec", np.zeros(5), np.zeros((5, 21)), np.zeros((5, 5)),
                     GaussMarkov(sigma, L, order=2, per="distance"))
    np.testing.assert_array_equal(kf.P, snap)  # refused before anything changed
    assert [b.name for b in kf.aug] == ["e"]


def test_path_scale_block_sums_the_relative_error_of_each_step() -> None:
    """psi <- psi + l dp (the scale of each increment, a VO's scale drift); its covariance over a
    step is the integrated random walk's: q [[dp dp^T dt/3, dp dt/2], [., dt]] after the transition."""
    rng = np.random.default_rng(SEED + 7)
    kf = make_filter(random_state(rng), random_spd(rng), 1.0)
    q = 4e-6
    kf.add_block("scale", "vec", np.array([0.1, 0.0, -0.2, 0.01]), np.zeros((4, 15)), np.diag([0.0, 0.0, 0.0, 1e-4]),
                 PathScaleDrift(q))
    P0 = kf.P.copy()
    d = np.array([3.0, -1.0, 0.5])
    P, x = _advance(kf, kf.P, kf.aug_x, 2.0, float(np.linalg.norm(d)), d)
    np.testing.assert_allclose(x["scale"], [0.1 + 0.01 * 3.0, -0.01, -0.2 + 0.005, 0.01], rtol=1e-12)
    A = np.eye(4)
    A[:3, 3] = d
    Q = q * 2.0 * np.block([[np.outer(d, d) / 3.0, d[:, None] / 2.0], [d[None, :] / 2.0, np.ones((1, 1))]])
    np.testing.assert_allclose(P[15:, 15:], A @ P0[15:, 15:] @ A.T + Q, rtol=1e-12, atol=1e-18)
    np.testing.assert_allclose(P[:15, 15:], P0[:15, 15:] @ A.T, atol=1e-15)
    P, x = _advance(kf, P, x, 1.0, 0.0, np.zeros(3))  # hovering: psi holds, l still walks
    np.testing.assert_allclose(np.diag(P)[15:18], np.diag(A @ P0[15:, 15:] @ A.T + Q)[:3], rtol=1e-12)
    with pytest.raises(FilterError, match="path-scale"):
        kf.add_block("bad", "vec", np.zeros(3), np.zeros((3, 19)), np.zeros((3, 3)), PathScaleDrift(q))


def test_horizontal_markov_block_moves_with_horizontal_travel_only() -> None:
    """per="horizontal_distance": the block decays and gains noise over the horizontal distance (a
    VO's along-track error: still in a vertical climb); a 2-component block takes a 2x2 noise frame
    that may shape the noise (here all of it along one direction)."""
    rng = np.random.default_rng(SEED + 9)
    kf = make_filter(random_state(rng), random_spd(rng), 1.0)
    sigma, L = np.array([0.8, 0.8]), 13.0
    kf.add_block("trk", "vec", np.array([0.2, -0.1, 0.0, 0.0]), np.zeros((4, 15)), np.zeros((4, 4)),
                 GaussMarkov(sigma, L, order=2, per="horizontal_distance"))
    u = np.array([0.6, 0.8])
    kf.set_markov_frame("trk", np.column_stack([u, np.zeros(2)]))
    x0, P0 = kf.aug_x["trk"].copy(), kf.P.copy()
    P, x = _advance(kf, kf.P, kf.aug_x, 2.0, 1.4, np.array([0.0, 0.0, 1.4]), 0.0)  # climbing
    np.testing.assert_array_equal(x["trk"], x0)
    np.testing.assert_array_equal(P, P0)
    for _ in range(300):
        P, x = _advance(kf, P, x, 1.0, 2.0, np.array([1.2, 1.6, 0.0]), 2.0)
    np.testing.assert_allclose(P[15:17, 15:17], 0.64 * np.outer(u, u), atol=1e-9)
    np.testing.assert_allclose(P[17:19, 17:19], 0.64 * np.outer(u, u) / L**2, atol=1e-11)
    with pytest.raises(FilterError, match="state.trk"):
        kf.set_markov_frame("trk", np.eye(3))


def test_markov_frame_turns_the_noise_not_the_state() -> None:
    """A Gauss-Markov block driven along the axes of M: after many correlation lengths its
    covariance is M diag(sigma^2) M^T (and sigma^2/L^2 likewise for the derivative)."""
    rng = np.random.default_rng(SEED + 8)
    kf = make_filter(random_state(rng), random_spd(rng), 1.0)
    sigma = np.array([0.5, 0.2, 1.0])
    kf.add_block("slow", "vec", np.zeros(6), np.zeros((6, 15)), np.zeros((6, 6)),
                 GaussMarkov(sigma, 30.0, order=2, per="distance"))
    M = Rotation.from_rotvec([0.3, -0.2, 1.1]).as_matrix()
    kf.set_markov_frame("slow", M)
    P, x = kf.P.copy(), kf.aug_x
    for _ in range(200):
        P, x = _advance(kf, P, x, 1.0, 5.0)
    np.testing.assert_allclose(P[15:18, 15:18], M @ np.diag(sigma**2) @ M.T, atol=1e-6)
    np.testing.assert_allclose(P[18:21, 18:21], M @ np.diag(sigma**2) @ M.T / 900.0, atol=1e-8)
    with pytest.raises(FilterError, match="state.other"):
        kf.set_markov_frame("other", M)


def test_a_block_cloned_again_takes_its_new_covariance_and_keeps_the_rest() -> None:
    rng = np.random.default_rng(SEED + 21)
    kf = make_filter(random_state(rng), random_spd(rng), 1.0)
    J0 = 0.3 * rng.normal(size=(3, 15))
    kf.add_block("a", "vec", np.zeros(3), J0, random_spd(rng, 3, 1e-3), Constant())
    kf.add_block("b", "vec", np.ones(3), np.zeros((3, 18)), random_spd(rng, 3, 1e-2), Constant())
    P0 = kf.P.copy()
    J = np.zeros((3, 21))
    J[:, 0:15] = 0.2 * rng.normal(size=(3, 15))
    J[:, 18:21] = np.eye(3)  # from the other block too
    P_own = 1e-4 * np.eye(3)
    kf.reclone_block("a", np.full(3, 2.0), J, P_own)
    a, rest = slice(15, 18), np.r_[0:15, 18:21]
    np.testing.assert_allclose(kf.P[np.ix_(rest, rest)], P0[np.ix_(rest, rest)], atol=1e-15)
    np.testing.assert_allclose(kf.P[a, rest], (J @ P0)[:, rest], atol=1e-12)
    np.testing.assert_allclose(kf.P[a, a], J @ P0 @ J.T + P_own, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(kf.P) > 0) and np.array_equal(kf.aug_x["a"], np.full(3, 2.0))
    J[0, 15] = 1.0
    with pytest.raises(FilterError, match="old value"):
        kf.reclone_block("a", np.zeros(3), J, P_own)
