"""Shared by the filter's tests: random states and covariances, the error of one state w.r.t.
another, the IMU rates and forces of the one-step checks, and a filter built from them."""

from __future__ import annotations

import numpy as np

from uavpose.config import ImuConfig
from uavpose.filter.eskf import Eskf, NominalState
from uavpose.geometry import quat_normalize, quat_to_rot, so3_log

G_W = np.array([0.0, 0.0, -9.81])
SEED = 31

W0 = np.array([0.4, -0.7, 0.9])
W1 = W0 + np.array([0.05, 0.02, -0.03])
F0 = np.array([1.5, -2.0, 9.0])
F1 = F0 + np.array([0.1, -0.05, 0.2])


def random_state(rng: np.random.Generator) -> NominalState:
    return NominalState(
        rng.normal(size=3), quat_normalize(rng.normal(size=4)), rng.normal(size=3),
        0.1 * rng.normal(size=3), 0.02 * rng.normal(size=3),
    )


def error_of(true: NominalState, nom: NominalState) -> np.ndarray:
    """The error state of ``true`` w.r.t. ``nom``: additive, attitude local (DESIGN.md section 2)."""
    return np.concatenate([
        true.p_WB - nom.p_WB,
        so3_log(quat_to_rot(nom.q_WB).T @ quat_to_rot(true.q_WB)),
        true.v_WB - nom.v_WB,
        true.b_a - nom.b_a,
        true.b_g - nom.b_g,
    ])


def random_spd(rng: np.random.Generator, n: int = 15, scale: float = 1e-2) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T / n + 0.1 * np.eye(n))


def make_filter(x: NominalState, p0: np.ndarray, t0: float, imu: ImuConfig | None = None) -> Eskf:
    return Eskf(x, p0, t0, W0.copy(), F0.copy(), imu=imu or ImuConfig())


def random_imu(rng: np.random.Generator, n: int, t0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    dts = rng.uniform(0.002, 0.008, size=n)
    dts[n // 3] = 0.05  # one gap longer than imu.max_gap (4 periods = 0.02 s)
    t = t0 + np.cumsum(dts)
    gyro = W0 + 0.3 * rng.normal(size=(n, 3))
    acc = F0 + 1.0 * rng.normal(size=(n, 3))
    return t, gyro, acc
