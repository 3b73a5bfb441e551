"""Smooth trajectories and their exact, noise-free IMU samples (docs/design.md sections 4 and 12).

A :class:`Kinematics` holds, at each sample instant, the body pose, velocity, acceleration and
body angular rate, all consistent analytically. The IMU reads the specific force
``f_B = R_WBᵀ (a_W − g_W)`` with ``g_W = [0, 0, −g]`` and the rate ``ω_B`` (docs/design.md section 2).

Analytic test trajectories for the INS tests (docs/design.md section 4): :func:`constant_rate`,
:func:`coning`, :func:`circle`. Each returns a noise-free :class:`uavpose.dataset.Dataset` with
``imu`` and ``truth``. The multirotor flight of the scenarios is in :mod:`uavpose.sim.flight`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..dataset import Calibration, Dataset, ImuStream, Truth
from ..errors import ConfigError
from ..geometry import quats_mul, quats_to_rots_scipy, rots_to_quats_scipy, rpy_to_rot


@dataclass(frozen=True)
class Kinematics:
    """Exact motion of B in W at the instants ``t_s`` (N,). Arrays: p_W, v_W, a_W (N, 3) [m, m/s,
    m/s^2]; R_WB (N, 3, 3); omega_B (N, 3) [rad/s], the body rate with ``Ṙ_WB = R_WB [ω_B×]``."""

    t_s: np.ndarray
    p_W: np.ndarray
    v_W: np.ndarray
    a_W: np.ndarray
    R_WB: np.ndarray
    omega_B: np.ndarray


def specific_force_B(kin: Kinematics, gravity_m_s2: float) -> np.ndarray:
    """``f_B = R_WBᵀ (a_W − g_W)`` (docs/design.md section 2): what a perfect accelerometer reads."""
    a_minus_g = kin.a_W + np.array([0.0, 0.0, gravity_m_s2])
    return np.einsum("nji,nj->ni", kin.R_WB, a_minus_g)


def truth_of(kin: Kinematics, b_a: np.ndarray | None = None, b_g: np.ndarray | None = None) -> Truth:
    """The :class:`Truth` of a motion (biases zero unless given)."""
    n = len(kin.t_s)
    zeros = np.zeros((n, 3))
    return Truth(
        t_s=kin.t_s,
        p_WB=kin.p_W,
        q_WB=rots_to_quats_scipy(kin.R_WB),
        v_WB=kin.v_W,
        b_a=zeros if b_a is None else b_a,
        b_g=zeros if b_g is None else b_g,
    )


def motion_dataset(kin: Kinematics, name: str, gravity_m_s2: float = 9.81) -> Dataset:
    """A noise-free Dataset (imu + truth) of a motion, for the INS tests."""
    imu = ImuStream(t_s=kin.t_s, gyro_rad_s=kin.omega_B, acc_m_s2=specific_force_B(kin, gravity_m_s2))
    return Dataset(
        imu=imu,
        calib=Calibration(),
        truth=truth_of(kin),
        name=name,
        meta={"simulated": True, "scenario": name, "gravity_m_s2": gravity_m_s2, "noise_free": True},
    )


def sample_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """Sample instants ``k / rate`` for k = 0 .. floor(duration * rate), exactly on the grid."""
    if duration_s <= 0.0 or rate_hz <= 0.0:
        raise ConfigError(f"trajectory: duration_s and rate_hz must be positive, got {duration_s}, {rate_hz}")
    n = int(np.floor(duration_s * rate_hz + 1e-9)) + 1
    return np.arange(n) / rate_hz


def _rates_from_quat(q: np.ndarray, q_dot: np.ndarray) -> np.ndarray:
    """``ω_B = 2 vec(q* ⊗ q̇)`` for Hamilton ``q_WB`` (N, 4), vectorised."""
    return 2.0 * quats_mul(q * np.array([1.0, -1.0, -1.0, -1.0]), q_dot)[:, 1:]


# ---------------------------------------------------------------- analytic test motions


def constant_rate(
    omega_B: tuple[float, float, float] = (0.1, -0.2, 0.3),
    v_W: tuple[float, float, float] = (1.0, 0.5, 0.0),
    rpy0_rad: tuple[float, float, float] = (0.1, -0.05, 0.5),
    duration_s: float = 10.0,
    rate_hz: float = 200.0,
    gravity_m_s2: float = 9.81,
) -> Dataset:
    """Constant body rate and constant velocity: ``R(t) = R0 Exp(ω t)``, ``p(t) = v t``."""
    t = sample_times(duration_s, rate_hz)
    w = np.asarray(omega_B, dtype=float)
    r = rpy_to_rot(np.asarray(rpy0_rad, dtype=float)) @ Rotation.from_rotvec(t[:, None] * w).as_matrix()
    v = np.tile(np.asarray(v_W, dtype=float), (len(t), 1))
    kin = Kinematics(t, t[:, None] * v[0], v, np.zeros_like(v), r, np.tile(w, (len(t), 1)))
    return motion_dataset(kin, "constant-rate", gravity_m_s2)


def coning(
    half_angle_rad: float = 0.1,
    cone_rate_rad_s: float = 2.0 * np.pi,
    duration_s: float = 10.0,
    rate_hz: float = 200.0,
    gravity_m_s2: float = 9.81,
) -> Dataset:
    """Classic coning at rest: ``q(t) = [cos β/2, sin β/2 cos Ωt, sin β/2 sin Ωt, 0]``; the body
    rate has a constant component along z and a rotating one in x-y (the two-sample coning
    correction's test case, docs/design.md 4.2)."""
    t = sample_times(duration_s, rate_hz)
    c, s = np.cos(half_angle_rad / 2.0), np.sin(half_angle_rad / 2.0)
    ph = cone_rate_rad_s * t
    q = np.stack([np.full_like(t, c), s * np.cos(ph), s * np.sin(ph), np.zeros_like(t)], axis=1)
    q_dot = np.stack(
        [np.zeros_like(t), -s * cone_rate_rad_s * np.sin(ph), s * cone_rate_rad_s * np.cos(ph), np.zeros_like(t)],
        axis=1,
    )
    zeros = np.zeros((len(t), 3))
    kin = Kinematics(t, zeros, zeros, zeros, quats_to_rots_scipy(q), _rates_from_quat(q, q_dot))
    return motion_dataset(kin, "coning", gravity_m_s2)


def circle(
    radius_m: float = 2.0,
    speed_m_s: float = 1.0,
    duration_s: float = 20.0,
    rate_hz: float = 200.0,
    gravity_m_s2: float = 9.81,
) -> Dataset:
    """Level circle at constant speed in the x-y plane, centred at the origin, body x along the
    velocity (the paper's 2 m IMU circle, section 5.2.1): ``ω_B = [0, 0, v/r]``."""
    t = sample_times(duration_s, rate_hz)
    rate = speed_m_s / radius_m
    ph = rate * t
    cph, sph = np.cos(ph), np.sin(ph)
    zero = np.zeros_like(t)
    p = radius_m * np.stack([cph, sph, zero], axis=1)
    v = speed_m_s * np.stack([-sph, cph, zero], axis=1)
    a = -speed_m_s * rate * np.stack([cph, sph, zero], axis=1)
    r = Rotation.from_euler("z", (ph + np.pi / 2.0)[:, None]).as_matrix()
    w = np.stack([zero, zero, np.full_like(t, rate)], axis=1)
    return motion_dataset(Kinematics(t, p, v, a, r, w), "circle", gravity_m_s2)
