"""The compiled SO(3) functions against uavpose.geometry (the reference): to 1e-12, on both
sides of each series threshold and near pi."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose import geometry
from uavpose.filter import kernel_so3

ANGLES = [0.0, 1e-10, 1e-7, 1e-6, 1e-4, 0.3, 2.0, np.pi - 1e-6]


@pytest.mark.parametrize("angle", ANGLES)
def test_so3_functions_equal_the_reference(angle: float) -> None:
    rng = np.random.default_rng(int(1e6 * angle) % 1000)
    for _ in range(5):
        axis = rng.normal(size=3)
        phi = angle * axis / np.linalg.norm(axis)
        R = geometry.so3_exp(phi)
        np.testing.assert_allclose(kernel_so3.skew(phi), geometry.skew(phi), rtol=0, atol=0)
        np.testing.assert_allclose(kernel_so3.so3_exp(phi), R, rtol=0, atol=1e-12)
        np.testing.assert_allclose(kernel_so3.right_jacobian(phi), geometry.right_jacobian(phi), rtol=0, atol=1e-12)
        np.testing.assert_allclose(kernel_so3.so3_log(R), geometry.so3_log(R), rtol=0, atol=1e-12)
        q = geometry.quat_normalize(rng.normal(size=4))
        np.testing.assert_allclose(kernel_so3.quat_to_rot(q), geometry.quat_to_rot(q), rtol=0, atol=1e-15)
        A, v = rng.normal(size=(3, 3)), rng.normal(size=3)
        np.testing.assert_allclose(kernel_so3.mat3(A, R), A @ R, rtol=0, atol=1e-14)
        np.testing.assert_allclose(kernel_so3.vec3(A, v), A @ v, rtol=0, atol=1e-14)
