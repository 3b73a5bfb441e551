"""Visual pose model (DESIGN.md 3.4): H against the numeric derivative of the residual on the
manifold, with a camera that is rotated and offset from the body (the case the paper gets wrong)."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.filter.eskf import Idx, NominalState, inject
from uavpose.geometry import make_pose, pose_inv, quat_normalize, quat_to_rot, rot_to_quat, rpy_to_rot, so3_exp
from uavpose.models.visual_pose import visual_pose_model, visual_pose_model_compiled, vo_to_world
from model_jacobian import numeric_h

SEED = 7
# camera looking forward and 30 deg down, mounted 12 cm ahead, 5 cm right, 3 cm below the IMU
R_BC = rpy_to_rot(np.radians([-120.0, 0.0, -90.0]))
T_BC = make_pose(R_BC, np.array([0.12, -0.05, -0.03]))


def _state(rng: np.random.Generator) -> NominalState:
    q = rot_to_quat(rpy_to_rot(np.radians([12.0, -7.0, 135.0])))
    return NominalState(rng.normal(size=3), q, rng.normal(size=3), 0.05 * rng.normal(size=3), 0.01 * rng.normal(size=3))


def _camera(x: NominalState) -> tuple[np.ndarray, np.ndarray]:
    r = quat_to_rot(x.q_WB)
    return x.p_WB + r @ T_BC[:3, 3], r @ R_BC




def test_h_matches_numeric_derivative_at_zero_residual() -> None:
    x = _state(np.random.default_rng(SEED))
    p_meas, r_meas = _camera(x)
    r, H, R = visual_pose_model(x, p_meas, r_meas, T_BC, 0.05, 0.01)
    np.testing.assert_allclose(r, 0.0, atol=1e-14)
    hn = numeric_h(lambda s: visual_pose_model(s, p_meas, r_meas, T_BC, 0.05, 0.01)[0], x)
    np.testing.assert_allclose(H, hn, rtol=0, atol=1e-8)
    np.testing.assert_allclose(H[3:6, Idx.theta], R_BC.T, atol=1e-15)
    # the paper's I_3 block (P30) is wrong for this R_BC
    assert np.abs(hn[3:6, Idx.theta] - np.eye(3)).max() > 0.5
    np.testing.assert_allclose(R, np.diag([0.05**2] * 3 + [0.01**2] * 3))


@pytest.mark.parametrize("size", [1e-3, 1e-2])
def test_h_at_nonzero_residual_and_residual_linearization(size: float) -> None:
    """With a true state off the nominal by dx, r ~= H dx to O(|dx|^2), and H matches the numeric
    derivative to O(|r_theta|) (the Log's Jacobian J_l^-1(r_theta) = I + [r_theta x]/2 + ...)."""
    rng = np.random.default_rng(SEED)
    x = _state(rng)
    dx = size * rng.normal(size=15)
    dx[Idx.ba] = dx[Idx.bg] = 0.0
    p_meas, r_meas = _camera(inject(x, dx))
    r, H, _ = visual_pose_model(x, p_meas, r_meas, T_BC, 0.05, 0.01)
    assert np.abs(r - H @ dx).max() < 2.0 * np.linalg.norm(dx) ** 2
    hn = numeric_h(lambda s: visual_pose_model(s, p_meas, r_meas, T_BC, 0.05, 0.01)[0], x)
    assert np.abs(H - hn).max() < 0.6 * np.linalg.norm(r[3:6]) + 1e-8
    np.testing.assert_allclose(H[0:3], hn[0:3], rtol=0, atol=1e-8)  # the position rows are exact


def test_residual_signs() -> None:
    """r_p = p~ - p^, r_theta = Log(R^_WC^T R~_WC) (DESIGN.md 3.4)."""
    x = _state(np.random.default_rng(SEED))
    p_hat, r_hat = _camera(x)
    d = np.array([0.1, -0.2, 0.3])
    phi = np.array([0.01, 0.02, -0.03])
    r, _, _ = visual_pose_model(x, p_hat + d, r_hat @ so3_exp(phi), T_BC, 0.05, 0.01)
    np.testing.assert_allclose(r, np.r_[d, phi], atol=1e-14)


def test_vo_to_world_inverts_the_vo_frame() -> None:
    rng = np.random.default_rng(SEED)
    T_WV = make_pose(so3_exp(rng.normal(size=3)), rng.normal(size=3))
    T_WC = make_pose(so3_exp(rng.normal(size=3)), rng.normal(size=3))
    lam = 18.265
    T_VC = pose_inv(T_WV) @ T_WC
    p_VC = T_VC[:3, 3] / lam  # VO units
    p_WC, R_WC = vo_to_world(p_VC, T_VC[:3, :3], lam, T_WV)
    np.testing.assert_allclose(p_WC, T_WC[:3, 3], atol=1e-13)
    np.testing.assert_allclose(R_WC, T_WC[:3, :3], atol=1e-14)


@pytest.mark.parametrize("seed", range(5))
def test_compiled_model_equals_the_model(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = NominalState(rng.normal(size=3), quat_normalize(rng.normal(size=4)), rng.normal(size=3), np.zeros(3), np.zeros(3))
    T_BC = make_pose(so3_exp(rng.normal(size=3)), 0.1 * rng.normal(size=3))
    args = (x, rng.normal(size=3), so3_exp(rng.normal(size=3) * (3.0 if seed == 4 else 0.1)), T_BC, 0.02, 0.01)
    for a, b in zip(visual_pose_model(*args), visual_pose_model_compiled(*args)):
        assert a.shape == b.shape
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)
