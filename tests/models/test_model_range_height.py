"""Range height over flat ground (DESIGN.md 3.5): H against the numeric derivative, non-level
attitude and a tilted, offset sensor; the measured height depends on the attitude too."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.filter.eskf import Idx, NominalState
from uavpose.geometry import make_pose, quat_to_rot, rot_to_quat, rpy_to_rot
from uavpose.models.range_height import range_height_model, tilt_cosine
from model_jacobian import numeric_h

SEED = 11
# beam along the sensor's +z: pointing down (roll pi) with a 4 deg mounting tilt, offset lever arm
T_BR = make_pose(rpy_to_rot(np.radians([184.0, -3.0, 20.0])), np.array([0.05, 0.02, -0.04]))
GROUND_Z = -0.3


def _state(rng: np.random.Generator, rpy_deg=(10.0, -8.0, 30.0)) -> NominalState:
    q = rot_to_quat(rpy_to_rot(np.radians(rpy_deg)))
    p = np.array([rng.normal(), rng.normal(), 2.5])
    return NominalState(p, q, rng.normal(size=3), 0.05 * rng.normal(size=3), 0.01 * rng.normal(size=3))


def _range_of(x: NominalState) -> float:
    """The reading a perfect sensor gives at x: slant range to the plane z = GROUND_Z."""
    r = quat_to_rot(x.q_WB)
    height = x.p_WB[2] + (r @ T_BR[:3, 3])[2] - GROUND_Z
    return height / tilt_cosine(r, T_BR)




def test_tilt_cosine_is_one_for_level_down_beam() -> None:
    assert tilt_cosine(np.eye(3), make_pose(rpy_to_rot(np.array([np.pi, 0.0, 0.0])), np.zeros(3))) == pytest.approx(1.0)
    c = tilt_cosine(rpy_to_rot(np.radians([10.0, 0.0, 0.0])), make_pose(rpy_to_rot(np.array([np.pi, 0.0, 0.0])), np.zeros(3)))
    assert c == pytest.approx(np.cos(np.radians(10.0)), abs=1e-15)


@pytest.mark.parametrize("rpy_deg", [(10.0, -8.0, 30.0), (-25.0, 15.0, -120.0)])
def test_h_matches_numeric_derivative(rpy_deg) -> None:
    x = _state(np.random.default_rng(SEED), rpy_deg)
    rng_m = _range_of(x)
    r, H, R = range_height_model(x, rng_m, T_BR, GROUND_Z, 0.02)
    assert abs(r[0]) < 1e-14
    hn = numeric_h(lambda s: range_height_model(s, rng_m, T_BR, GROUND_Z, 0.02)[0], x)
    np.testing.assert_allclose(H, hn, rtol=0, atol=1e-8)
    assert np.abs(H[0, Idx.theta]).max() > 0.05  # non-level: the attitude columns matter
    np.testing.assert_array_equal(H[0, 6:], 0.0)
    np.testing.assert_allclose(R, [[0.02**2]])
    # off the truth the Jacobian is still the derivative (the model is smooth in the reading)
    hn2 = numeric_h(lambda s: range_height_model(s, 1.3 * rng_m, T_BR, GROUND_Z, 0.02)[0], x)
    np.testing.assert_allclose(range_height_model(x, 1.3 * rng_m, T_BR, GROUND_Z, 0.02)[1], hn2, rtol=0, atol=1e-8)


def test_residual_is_height_error() -> None:
    """A state 0.1 m too high gives r = -0.1 (measured height minus predicted height)."""
    rng = np.random.default_rng(SEED)
    x = _state(rng)
    rng_m = _range_of(x)
    up = NominalState(x.p_WB + np.array([0.0, 0.0, 0.1]), x.q_WB, x.v_WB, x.b_a, x.b_g)
    r, H, _ = range_height_model(up, rng_m, T_BR, GROUND_Z, 0.02)
    assert r[0] == pytest.approx(-0.1, abs=1e-12)
    # residual decreases by H dx: moving the state back down by 0.1 closes it
    assert r[0] - H[0] @ np.r_[0, 0, -0.1, np.zeros(12)] == pytest.approx(0.0, abs=1e-12)
