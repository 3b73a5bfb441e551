"""The camera-IMU time offset in the visual pose (docs/design.md 3.9): the sign convention against
the body's real motion, H's t_d column and its order-t_d core terms against the numeric derivative
of the shifted model, and the shift applied to a model with augmented columns."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.filter.eskf import Idx, NominalState, inject
from uavpose.geometry import make_pose, quat_to_rot, rot_to_quat, rpy_to_rot, so3_exp, so3_log
from uavpose.models.time_offset import camera_rates, time_shifted, time_shifted_compiled
from uavpose.models.visual_pose import visual_pose_model
from model_jacobian import numeric_h

SEED = 11
R_BC = rpy_to_rot(np.radians([-120.0, 0.0, -90.0]))
T_BC = make_pose(R_BC, np.array([0.12, -0.05, -0.03]))
SIG_P, SIG_TH = 0.05, 0.01


def _state(rng: np.random.Generator) -> NominalState:
    q = rot_to_quat(rpy_to_rot(np.radians([12.0, -7.0, 135.0])))
    return NominalState(rng.normal(size=3), q, rng.normal(size=3), 0.05 * rng.normal(size=3), 0.02 * rng.normal(size=3))


def _camera_at(x: NominalState, w_B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The TRUE camera pose ``dt`` later, the body moving at constant v_WB and body rate w_B
    (exact: R_WB(t + dt) = R_WB Exp(w_B dt), p_WB(t + dt) = p_WB + v dt)."""
    R_WB = quat_to_rot(x.q_WB) @ so3_exp(w_B * dt)
    p_WB = x.p_WB + x.v_WB * dt
    return p_WB + R_WB @ T_BC[:3, 3], R_WB @ R_BC


def _shifted_white(x: NominalState, gyro: np.ndarray, t_d: float, p_meas, R_meas, n: int = Idx.N, col=None):
    return time_shifted(visual_pose_model(x, p_meas, R_meas, T_BC, SIG_P, SIG_TH), x, gyro, T_BC, t_d, n, col)


def _first_order_residual(x: NominalState, gyro: np.ndarray, t_d: float, p_meas, R_meas) -> np.ndarray:
    """The model written out independently: the camera at the stamp advanced by t_d to first order."""
    R_WB = quat_to_rot(x.q_WB)
    w_B = gyro - x.b_g
    p_pred = x.p_WB + R_WB @ T_BC[:3, 3] + (x.v_WB + R_WB @ np.cross(w_B, T_BC[:3, 3])) * t_d
    R_pred = R_WB @ R_BC @ so3_exp(R_BC.T @ w_B * t_d)
    return np.concatenate([p_meas - p_pred, so3_log(R_pred.T @ R_meas)])


@pytest.mark.parametrize("t_d", [0.03, -0.06])
def test_a_pose_stamped_t_shows_the_body_at_t_plus_t_d(t_d: float) -> None:
    """The sign convention against the kinematics: the camera pose of t + t_d, fused at t,
    leaves a residual of order t_d^2 once advanced by t_d, of order t_d without, and of order
    2 t_d advanced the wrong way."""
    rng = np.random.default_rng(SEED)
    x = _state(rng)
    w_B = np.array([0.4, -0.3, 0.9])  # rad/s
    gyro = w_B + x.b_g
    p_meas, R_meas = _camera_at(x, w_B, t_d)
    r_right = _shifted_white(x, gyro, t_d, p_meas, R_meas)[0]
    r_none = visual_pose_model(x, p_meas, R_meas, T_BC, SIG_P, SIG_TH)[0]
    r_wrong = _shifted_white(x, gyro, -t_d, p_meas, R_meas)[0]
    v_WC, w_C = camera_rates(x, gyro, T_BC)
    np.testing.assert_allclose(r_none, np.r_[v_WC, w_C] * t_d, rtol=0, atol=0.1 * abs(t_d) * np.abs(np.r_[v_WC, w_C]).max())
    assert np.abs(r_right).max() < 1.0 * t_d**2
    assert np.abs(r_wrong).max() > 1.9 * abs(t_d) * np.abs(w_C).max()


def test_h_matches_the_numeric_derivative_of_the_shifted_model() -> None:
    """At the shifted model's zero residual: t_d's column and every position row exact, the
    attitude rows of the core to O(|omega t_d|) (the model's own neglect of the Log's Jacobian,
    now at the rotation over t_d)."""
    rng = np.random.default_rng(SEED + 1)
    x = _state(rng)
    gyro = np.array([0.5, 0.8, -1.2])
    t_d = 0.04
    w_C = R_BC.T @ (gyro - x.b_g)
    p_meas = x.p_WB + quat_to_rot(x.q_WB) @ T_BC[:3, 3] + camera_rates(x, gyro, T_BC)[0] * t_d
    R_meas = quat_to_rot(x.q_WB) @ R_BC @ so3_exp(w_C * t_d)
    n = Idx.N + 3
    r, H, R = _shifted_white(x, gyro, t_d, p_meas, R_meas, n, col=Idx.N + 1)
    np.testing.assert_allclose(r, _first_order_residual(x, gyro, t_d, p_meas, R_meas), atol=1e-14)
    np.testing.assert_allclose(r, 0.0, atol=1e-14)
    hn = numeric_h(lambda s: _first_order_residual(s, gyro, t_d, p_meas, R_meas), x)
    np.testing.assert_allclose(H[0:3, :Idx.N], hn[0:3], rtol=0, atol=1e-8)
    assert np.abs(H[3:6, :Idx.N] - hn[3:6]).max() < 1.0 * np.linalg.norm(w_C * t_d)
    eps = 1e-6
    h_td = (_first_order_residual(x, gyro, t_d - eps, p_meas, R_meas)
            - _first_order_residual(x, gyro, t_d + eps, p_meas, R_meas)) / (2 * eps)
    np.testing.assert_allclose(H[:, Idx.N + 1], h_td, rtol=0, atol=1e-8)
    assert not H[:, [Idx.N, Idx.N + 2]].any()  # the other augmented columns stay as the model left them
    np.testing.assert_allclose(R, np.diag([SIG_P**2] * 3 + [SIG_TH**2] * 3))


def test_the_core_terms_of_order_t_d_are_the_numeric_ones() -> None:
    """The dv, dtheta and db_g columns that the shift adds: H(t_d) - H(0) against the numeric
    derivative's difference (exact on the position rows)."""
    rng = np.random.default_rng(SEED + 2)
    x = _state(rng)
    gyro = np.array([-0.7, 0.2, 1.5])
    p_meas, R_meas = _camera_at(x, gyro - x.b_g, 0.05)
    dH = _shifted_white(x, gyro, 0.05, p_meas, R_meas)[1] - _shifted_white(x, gyro, 0.0, p_meas, R_meas)[1]
    dn = (numeric_h(lambda s: _first_order_residual(s, gyro, 0.05, p_meas, R_meas), x)
          - numeric_h(lambda s: _first_order_residual(s, gyro, 0.0, p_meas, R_meas), x))
    np.testing.assert_allclose(dH[0:3], dn[0:3], rtol=0, atol=1e-8)
    assert np.abs(dH[0:3, Idx.v] - 0.05 * np.eye(3)).max() < 1e-15
    # attitude rows: at the shifted model's zero residual, to O(|omega t_d| t_d)
    psi = np.linalg.norm(R_BC.T @ (gyro - x.b_g) * 0.05)
    hn = numeric_h(lambda s: _first_order_residual(s, gyro, 0.05, p_meas, R_meas), x)
    assert np.abs(dH[3:6, Idx.bg] - hn[3:6, Idx.bg]).max() < psi * 0.05
    assert np.abs(dH[3:6, Idx.bg]).max() > 0.02


def test_a_model_with_augmented_columns_keeps_them() -> None:
    """An (r, H, R) with n columns (the anchored model's): its columns kept, t_d's set, r and R
    the same shifted values as from the 15-column H."""
    rng = np.random.default_rng(SEED + 3)
    x = _state(rng)
    gyro = rng.normal(size=3)
    r, H, R = visual_pose_model(x, rng.normal(size=3), so3_exp(rng.normal(size=3)), T_BC, SIG_P, SIG_TH)
    n = Idx.N + 5
    H_aug = np.hstack([H, rng.normal(size=(6, 4)), np.zeros((6, 1))])
    a = time_shifted((r, H, R), x, gyro, T_BC, 0.02, n, n - 1)
    b = time_shifted((r, H_aug, R), x, gyro, T_BC, 0.02, n, n - 1)
    np.testing.assert_allclose(b[0], a[0], atol=0)
    np.testing.assert_allclose(b[1][:, Idx.N:n - 1], H_aug[:, Idx.N:n - 1], atol=0)
    np.testing.assert_allclose(b[1][:, :Idx.N], a[1][:, :Idx.N], atol=0)
    np.testing.assert_allclose(b[1][:, n - 1], a[1][:, n - 1], atol=0)
    assert np.abs(a[1][:, n - 1]).min() > 0.0


def test_no_column_and_zero_offset_leave_the_model_alone() -> None:
    rng = np.random.default_rng(SEED + 4)
    x = _state(rng)
    meas = visual_pose_model(x, rng.normal(size=3), so3_exp(rng.normal(size=3)), T_BC, SIG_P, SIG_TH)
    r, H, R = time_shifted(meas, x, rng.normal(size=3), T_BC, 0.0, Idx.N, None)
    for a, b in zip((r, H, R), meas):
        np.testing.assert_allclose(a, b, atol=1e-15)
    x2 = inject(x, np.zeros(15))
    assert time_shifted(meas, x2, np.zeros(3), T_BC, 0.1, Idx.N + 1, Idx.N)[1].shape == (6, Idx.N + 1)


@pytest.mark.parametrize("n, col", [(Idx.N, None), (Idx.N + 4, Idx.N + 2), (Idx.N + 1, Idx.N)])
def test_compiled_shift_equals_the_model(n: int, col) -> None:
    """The numba kernel against the readable routine, on random states, rates, offsets and an H
    already as wide as the filter: the same r and H to 1e-12, R passed through."""
    rng = np.random.default_rng(SEED + 1)
    for _ in range(20):
        x = _state(rng)
        r = np.concatenate([rng.normal(size=3), 0.3 * rng.normal(size=3)])
        H = rng.normal(size=(6, n if rng.random() < 0.5 else Idx.N))
        R = np.diag(rng.uniform(0.01, 1.0, 6))
        args = ((r, H, R), x, rng.normal(size=3), T_BC, float(rng.normal(0.0, 0.05)), n, col)
        for a, b in zip(time_shifted(*args), time_shifted_compiled(*args)):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
