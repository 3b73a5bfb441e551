"""A simple strapdown integrator for the simulator's consistency tests (independent of uavpose.filter.ins)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def integrate_imu(t_s, gyro, acc, R0, v0, p0, gravity_m_s2):
    """Attitude by the trapezoid rate increment with the two-sample coning term, velocity and
    position by the trapezoid rule. Returns R (N,3,3), v (N,3), p (N,3)."""
    n = len(t_s)
    dt = np.diff(t_s)
    dtheta = 0.5 * (gyro[1:] + gyro[:-1]) * dt[:, None]
    sigma = dtheta.copy()
    sigma[1:] += np.cross(dtheta[:-1], dtheta[1:]) / 12.0
    steps = Rotation.from_rotvec(sigma)
    rots = [Rotation.from_matrix(R0)]
    for k in range(n - 1):
        rots.append(rots[-1] * steps[k])
    R = Rotation.concatenate(rots).as_matrix()
    a_W = np.einsum("nij,nj->ni", R, acc) - np.array([0.0, 0.0, gravity_m_s2])
    v = np.vstack([v0, v0 + np.cumsum(0.5 * (a_W[1:] + a_W[:-1]) * dt[:, None], axis=0)])
    p = np.vstack([p0, p0 + np.cumsum(0.5 * (v[1:] + v[:-1]) * dt[:, None], axis=0)])
    return R, v, p
