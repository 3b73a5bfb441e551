"""Magnetometer heading (DESIGN.md 3.5): H against the numeric derivative with a tilted body and
an inclined field; the residual's sign and wrap."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.align import world_field_direction
from uavpose.filter.eskf import Idx, NominalState
from uavpose.geometry import quat_to_rot, rot_to_quat, rpy_to_rot
from uavpose.models.mag import mag_heading_model, mag_yaw_model
from model_jacobian import numeric_h

SEED = 17
INCL, DECL = np.radians(45.0), np.radians(-3.0)


def _state(rpy_deg) -> NominalState:
    rng = np.random.default_rng(SEED)
    q = rot_to_quat(rpy_to_rot(np.radians(rpy_deg)))
    return NominalState(rng.normal(size=3), q, rng.normal(size=3), 0.05 * rng.normal(size=3), 0.01 * rng.normal(size=3))


def _field_B(x: NominalState) -> np.ndarray:
    return 50.0 * quat_to_rot(x.q_WB).T @ world_field_direction(INCL, DECL)




@pytest.mark.parametrize("rpy_deg", [(15.0, -10.0, 40.0), (-30.0, 20.0, 175.0), (5.0, 35.0, -100.0)])
def test_h_matches_numeric_derivative(rpy_deg) -> None:
    x = _state(rpy_deg)
    field = _field_B(x)
    r, H, R = mag_heading_model(x, field, DECL, np.radians(1.0))
    assert abs(r[0]) < 1e-12
    hn = numeric_h(lambda s: mag_heading_model(s, field, DECL, np.radians(1.0))[0], x)
    np.testing.assert_allclose(H, hn, rtol=0, atol=1e-8)
    assert np.abs(H[0, Idx.theta]).max() > 0.3
    np.testing.assert_array_equal(np.delete(H[0], np.r_[3:6]), 0.0)
    np.testing.assert_allclose(R, [[np.radians(1.0) ** 2]])


def test_residual_sign_and_wrap() -> None:
    """Yawing the nominal state by +delta about W's up turns the predicted field's azimuth (east of
    north) by -delta, so r = D - azimuth = +delta; r decreases by H dx for the correcting dx."""
    x = _state((15.0, -10.0, 40.0))
    field = _field_B(x)
    delta = np.radians(5.0)
    ry = rpy_to_rot(np.array([0.0, 0.0, delta]))
    turned = NominalState(x.p_WB, rot_to_quat(ry @ quat_to_rot(x.q_WB)), x.v_WB, x.b_a, x.b_g)
    r, H, _ = mag_heading_model(turned, field, DECL, 0.01)
    assert r[0] == pytest.approx(delta, abs=1e-12)
    # the correcting local error: R = R_turned Exp(dtheta) with dtheta = R_turned^T (-delta e_z)
    dx = np.zeros(15)
    dx[Idx.theta] = quat_to_rot(turned.q_WB).T @ np.array([0.0, 0.0, -delta])
    assert abs(r[0] - H[0] @ dx) < 0.01 * delta
    # near the +-pi boundary the residual is wrapped, not 2 pi
    r_far, _, _ = mag_heading_model(x, field, DECL + np.radians(359.0), 0.01)
    assert r_far[0] == pytest.approx(np.radians(-1.0), abs=1e-12)


@pytest.mark.parametrize("rpy_deg", [(15.0, -10.0, 40.0), (-30.0, 20.0, 175.0), (5.0, 35.0, -100.0)])
def test_the_yaw_model_turns_the_heading_alone(rpy_deg) -> None:
    """Along a rotation about the world's vertical, the yaw model's H is the true derivative; about
    a horizontal axis (a tilt) it is zero, where the full model's is not."""
    x = _state(rpy_deg)
    field = _field_B(x)
    r, H, R = mag_yaw_model(x, field, DECL, np.radians(1.0))
    r_full, H_full, _ = mag_heading_model(x, field, DECL, np.radians(1.0))
    assert r == r_full and R[0, 0] == np.radians(1.0) ** 2
    R_WB = quat_to_rot(x.q_WB)
    yaw, east, north = (R_WB.T @ e for e in np.eye(3)[[2, 0, 1]])  # body-frame axes of world rotations
    assert H[0, Idx.theta] @ yaw == pytest.approx(H_full[0, Idx.theta] @ yaw, abs=1e-12)
    assert H[0, Idx.theta] @ east == pytest.approx(0.0, abs=1e-12)
    assert H[0, Idx.theta] @ north == pytest.approx(0.0, abs=1e-12)
    assert abs(H_full[0, Idx.theta] @ north) > 0.5  # the full model tilts with an inclined field (tan 45 deg)
    np.testing.assert_array_equal(np.delete(H[0], np.r_[3:6]), 0.0)
