"""Zero-velocity and fixed-position pseudo-measurements (DESIGN.md 3.5, 5.3)."""

from __future__ import annotations

import numpy as np

from uavpose.filter.eskf import Idx, NominalState, inject
from uavpose.geometry import quat_normalize
from uavpose.models.zupt import fixed_position_model, zero_velocity_model
from model_jacobian import numeric_h

SEED = 13


def _state() -> NominalState:
    rng = np.random.default_rng(SEED)
    return NominalState(rng.normal(size=3), quat_normalize(rng.normal(size=4)), rng.normal(size=3),
                        0.05 * rng.normal(size=3), 0.01 * rng.normal(size=3))




def test_zero_velocity_h_and_residual() -> None:
    x = _state()
    r, H, R = zero_velocity_model(x, 0.01)
    np.testing.assert_array_equal(r, -x.v_WB)
    np.testing.assert_allclose(H, numeric_h(lambda s: zero_velocity_model(s, 0.01)[0], x), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(H[:, Idx.v], np.eye(3))
    np.testing.assert_allclose(R, 1e-4 * np.eye(3))
    # injecting the residual as dv brings the velocity to zero
    dx = np.zeros(15)
    dx[Idx.v] = r
    np.testing.assert_allclose(inject(x, dx).v_WB, 0.0, atol=1e-15)


def test_fixed_position_h_and_residual() -> None:
    x = _state()
    p_W = np.array([0.5, -0.2, 0.1])
    r, H, R = fixed_position_model(x, p_W, 0.001)
    np.testing.assert_allclose(r, p_W - x.p_WB, atol=0)
    np.testing.assert_allclose(H, numeric_h(lambda s: fixed_position_model(s, p_W, 0.001)[0], x), rtol=0, atol=1e-9)
    np.testing.assert_allclose(R, 1e-6 * np.eye(3))
