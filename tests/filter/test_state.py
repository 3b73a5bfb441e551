"""The core's state (DESIGN.md section 3.3): the reset Jacobian against the numeric reset map."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.filter.state import Idx, inject, reset_jacobian
from uavpose.geometry import right_jacobian

from .filter_helpers import SEED, error_of, random_state


@pytest.mark.parametrize("angle", [0.0, 0.005, 0.02, 0.05])
def test_reset_jacobian_against_numeric_reset_map(angle: float) -> None:
    """After injecting dx_hat, a small extra error e becomes error(inject(x, dx_hat + e), inject(x, dx_hat))
    = J e to O(|dtheta|^2): J = I - [dtheta x]/2 (DESIGN.md 3.3 step 5)."""
    rng = np.random.default_rng(SEED)
    x = random_state(rng)
    dx = 0.1 * rng.normal(size=15)
    dx[Idx.theta] = angle * np.array([0.6, -0.8, 0.0])
    base = inject(x, dx)
    eps = 1e-6
    jn = np.empty((15, 15))
    for i in range(15):
        e = np.zeros(15)
        e[i] = eps
        jn[:, i] = (error_of(inject(x, dx + e), base) - error_of(inject(x, dx - e), base)) / (2 * eps)
    j = reset_jacobian(dx[Idx.theta])
    assert np.abs(jn - j).max() < angle**2 / 6.0 + 1e-8
    np.testing.assert_allclose(jn[Idx.theta, Idx.theta], right_jacobian(dx[Idx.theta]), rtol=0, atol=1e-8)
    if angle > 0:  # the reset is not the identity, and its sign is checked
        assert np.abs(jn - np.eye(15)).max() > 0.3 * angle  # entries 0.5 * 0.8 * angle
        assert np.abs(jn - reset_jacobian(-dx[Idx.theta])).max() > 0.7 * angle
