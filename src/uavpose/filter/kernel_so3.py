"""SO(3) for compiled code: the functions of :mod:`uavpose.geometry` (the reference, which
tests/filter/test_kernel_so3.py compares these with to 1e-12) written for numba, the same
formulas and the same series near 0, for the measurement models' compiled paths."""

from __future__ import annotations

import numpy as np

from .kernel import njit


@njit(cache=True)
def skew(a):
    """``[a x]``, as :func:`uavpose.geometry.skew`."""
    m = np.zeros((3, 3))
    m[0, 1], m[0, 2], m[1, 0] = -a[2], a[1], a[2]
    m[1, 2], m[2, 0], m[2, 1] = -a[0], -a[1], a[0]
    return m


@njit(cache=True)
def mat3(a, b):
    """``a @ b`` of two 3x3 matrices (no BLAS call)."""
    out = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]
    return out


@njit(cache=True)
def vec3(a, v):
    """``a @ v``: a 3x3 matrix times a 3-vector."""
    return np.array([a[0, 0] * v[0] + a[0, 1] * v[1] + a[0, 2] * v[2],
                     a[1, 0] * v[0] + a[1, 1] * v[1] + a[1, 2] * v[2],
                     a[2, 0] * v[0] + a[2, 1] * v[1] + a[2, 2] * v[2]])


@njit(cache=True)
def quat_to_rot(q):
    """As :func:`uavpose.geometry.quat_to_rot`."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    r = np.empty((3, 3))
    r[0, 0], r[0, 1], r[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    r[1, 0], r[1, 1], r[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    r[2, 0], r[2, 1], r[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return r


@njit(cache=True)
def so3_exp(phi):
    """As :func:`uavpose.geometry.so3_exp` (Rodrigues, series below 1e-8 rad)."""
    angle = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    k = skew(phi)
    k2 = mat3(k, k)
    if angle < 1e-8:
        a, b = 1.0, 0.5
    else:
        a = np.sin(angle) / angle
        b = (1.0 - np.cos(angle)) / (angle * angle)
    return np.eye(3) + a * k + b * k2


@njit(cache=True)
def right_jacobian(phi):
    """As :func:`uavpose.geometry.right_jacobian` (series below 1e-5 rad)."""
    angle = np.sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2])
    k = skew(phi)
    k2 = mat3(k, k)
    if angle < 1e-5:
        a, b = 0.5, 1.0 / 6.0
    else:
        a = (1.0 - np.cos(angle)) / (angle * angle)
        b = (angle - np.sin(angle)) / (angle**3)
    return np.eye(3) - a * k + b * k2


@njit(cache=True)
def so3_log(m):
    """As :func:`uavpose.geometry.so3_log`: Shepperd's quaternion (w >= 0), then its rotation vector."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q = q / np.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[0] < 0.0:
        q = -q
    v = q[1:]
    sv = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if sv < 1e-12:
        return 2.0 * v / q[0]
    return v * (2.0 * np.arctan2(sv, q[0]) / sv)
