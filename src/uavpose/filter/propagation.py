"""Covariance propagation of the 15-state core (docs/design.md section 3.1-3.2; the paper's (P23)-(P27)).

Pure functions: the continuous error dynamics ``F``, ``G``, the IMU noise PSD, the discretization
and the covariance step. :mod:`uavpose.filter.kernel` computes the same in a compiled loop.
"""

from __future__ import annotations

import numpy as np

from ..config import ImuConfig
from ..geometry import quat_to_rot, skew
from .state import Idx


def error_jacobians(q_WB: np.ndarray, omega_hat: np.ndarray, f_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous ``F`` (15x15) and ``G`` (15x12) of docs/design.md 3.1 (P23, P24).

    Noise order ``n = [n_a, n_ba, n_g, n_bg]``.
    """
    r = quat_to_rot(q_WB)
    f = np.zeros((15, 15))
    f[Idx.p, Idx.v] = np.eye(3)
    f[Idx.theta, Idx.theta] = -skew(omega_hat)
    f[Idx.theta, Idx.bg] = -np.eye(3)
    f[Idx.v, Idx.theta] = -r @ skew(f_hat)
    f[Idx.v, Idx.ba] = -r
    g = np.zeros((15, 12))
    g[Idx.v, 0:3] = -r
    g[Idx.ba, 3:6] = np.eye(3)
    g[Idx.theta, 6:9] = -np.eye(3)
    g[Idx.bg, 9:12] = np.eye(3)
    return f, g


def noise_psd(imu: ImuConfig) -> np.ndarray:
    """``Q_c = diag(sigma_a^2 I, sigma_ba^2 I, sigma_g^2 I, sigma_bg^2 I)`` (12x12; docs/design.md 3.1)."""
    d = [imu.accelerometer_noise_density, imu.accelerometer_random_walk, imu.gyroscope_noise_density, imu.gyroscope_random_walk]
    return np.diag(np.repeat(np.square(d), 3))


def noise_diagonal(imu: ImuConfig) -> np.ndarray:
    """The diagonal of ``G Q_c G^T`` (15; docs/design.md 3.1): diagonal because each noise is isotropic,
    which the compiled kernel uses instead of ``G``."""
    d = np.zeros(15)
    d[Idx.theta] = imu.gyroscope_noise_density**2
    d[Idx.v] = imu.accelerometer_noise_density**2
    d[Idx.ba] = imu.accelerometer_random_walk**2
    d[Idx.bg] = imu.gyroscope_random_walk**2
    return d


def discretize(f: np.ndarray, g: np.ndarray, qc: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi = I + F dt + F^2 dt^2 / 2`` (P25) and trapezoidal ``Q_d`` (P26)."""
    fdt = f * dt_s
    phi = np.eye(15) + fdt + 0.5 * (fdt @ fdt)
    gqg = g @ qc @ g.T
    qd = 0.5 * (phi @ gqg @ phi.T + gqg) * dt_s
    return phi, qd


def covariance_step(p: np.ndarray, phi: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """``P <- Phi P Phi^T + Q_d``, symmetrized (P27)."""
    out = phi @ p @ phi.T + qd
    return 0.5 * (out + out.T)


def core_step(p: np.ndarray, phi: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """The core's step in a covariance with states after the 15 core ones, which stay put here:
    ``P_cc <- Phi P_cc Phi^T + Q_d``, ``P_ca <- Phi P_ca`` (not symmetrized: the augmented states'
    own step follows)."""
    out = p.copy()
    out[:Idx.N, :] = phi @ out[:Idx.N, :]
    out[:, :Idx.N] = out[:, :Idx.N] @ phi.T
    out[:Idx.N, :Idx.N] += qd
    return out
