"""Sensor models of the simulator: IMU noise and biases, magnetometer, range sensor (docs/design.md 12).

Each takes the exact :class:`~uavpose.sim.trajectory.Kinematics` (sub-sampled to the sensor's
instants) and its own ``numpy.random.Generator``; all random draws have fixed shapes, so the same
seed gives the same bytes whatever the motion. Functions are pure: they return new arrays.
"""

from __future__ import annotations

import math

import numpy as np

from ..config import ImuConfig
from ..dataset import ImuStream, MagStream, RangeStream
from .config import ImuSimConfig, MagSimConfig, RangeSimConfig
from .trajectory import Kinematics, specific_force_B


def imu_noise_of(cfg: ImuSimConfig) -> ImuConfig:
    """The continuous-time densities as the Dataset's calibration carries them."""
    return ImuConfig(
        accelerometer_noise_density=cfg.accelerometer_noise_density,
        accelerometer_random_walk=cfg.accelerometer_random_walk,
        gyroscope_noise_density=cfg.gyroscope_noise_density,
        gyroscope_random_walk=cfg.gyroscope_random_walk,
        rate_hz=cfg.rate_hz,
    )


def bias_walk(n: int, dt_s: float, turn_on_sigma: float, walk_density: float, rng: np.random.Generator) -> np.ndarray:
    """Bias per sample: a turn-on value plus a random walk, ``σ_b √Δt`` per step (docs/design.md 12)."""
    b0 = turn_on_sigma * rng.standard_normal(3)
    steps = walk_density * math.sqrt(dt_s) * rng.standard_normal((n, 3))
    steps[0] = 0.0
    return b0 + np.cumsum(steps, axis=0)


def simulate_imu(
    kin: Kinematics, cfg: ImuSimConfig, gravity_m_s2: float, rng: np.random.Generator
) -> tuple[ImuStream, np.ndarray, np.ndarray]:
    """IMU samples ``ω_m = ω_B + b_g + n_g``, ``f_m = f_B + b_a + n_a`` with white noise
    ``σ/√Δt`` per sample (docs/design.md sections 2 and 12). Returns the stream and the true biases
    ``b_a``, ``b_g`` (N, 3) at each sample."""
    n = len(kin.t_s)
    dt = 1.0 / cfg.rate_hz
    b_a = bias_walk(n, dt, cfg.acc_turn_on_bias_sigma_m_s2, cfg.accelerometer_random_walk, rng)
    b_g = bias_walk(n, dt, cfg.gyro_turn_on_bias_sigma_rad_s, cfg.gyroscope_random_walk, rng)
    n_a = cfg.accelerometer_noise_density / math.sqrt(dt) * rng.standard_normal((n, 3))
    n_g = cfg.gyroscope_noise_density / math.sqrt(dt) * rng.standard_normal((n, 3))
    acc = specific_force_B(kin, gravity_m_s2) + b_a + n_a
    gyro = kin.omega_B + b_g + n_g
    return ImuStream(t_s=kin.t_s, gyro_rad_s=gyro, acc_m_s2=acc), b_a, b_g


def earth_field_W(cfg: MagSimConfig) -> np.ndarray:
    """The field in W = ENU: ``F [cos I sin D, cos I cos D, −sin I]`` [uT] (docs/design.md 5.2)."""
    inc, dec = math.radians(cfg.inclination_deg), math.radians(cfg.declination_deg)
    return cfg.field_strength_uT * np.array([math.cos(inc) * math.sin(dec), math.cos(inc) * math.cos(dec), -math.sin(inc)])


def simulate_mag(kin: Kinematics, cfg: MagSimConfig, rng: np.random.Generator) -> MagStream:
    """``m_B = R_WBᵀ m_W + hard_iron_B + n`` [uT] at the instants of ``kin``."""
    m_B = np.einsum("nji,j->ni", kin.R_WB, earth_field_W(cfg))
    noise = cfg.noise_uT * rng.standard_normal(m_B.shape)
    return MagStream(t_s=kin.t_s, field_B=m_B + np.asarray(cfg.hard_iron_B_uT) + noise, unit="uT")


def true_range(kin: Kinematics, T_BR: np.ndarray, ground_z_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Distance along the sensor's +z to the flat ground ``z = ground_z_m`` and the beam's
    cosine to the vertical. Distance is NaN where the beam points up or level."""
    p_WR = kin.p_W + np.einsum("nij,j->ni", kin.R_WB, T_BR[:3, 3])
    beam_W = np.einsum("nij,j->ni", kin.R_WB, T_BR[:3, 2])
    cos_tilt = -beam_W[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        dist = np.where(cos_tilt > 1e-6, (p_WR[:, 2] - ground_z_m) / cos_tilt, np.nan)
    return dist, cos_tilt


def simulate_range(
    kin: Kinematics, cfg: RangeSimConfig, T_BR: np.ndarray, ground_z_m: float, rng: np.random.Generator
) -> RangeStream:
    """Ultrasonic readings: Gaussian noise, spurious short echoes (uniform in [min, true]),
    dropouts, and NaN beyond ``max_tilt_deg`` or outside ``[min_m, max_m]`` (docs/design.md 12)."""
    n = len(kin.t_s)
    dist, cos_tilt = true_range(kin, T_BR, ground_z_m)
    noise = cfg.noise_m * rng.standard_normal(n)
    spurious = rng.random(n) < cfg.spurious_probability
    short = rng.uniform(0.0, 1.0, n)
    dropped = rng.random(n) < cfg.dropout_probability
    reading = dist + noise
    reading = np.where(spurious, cfg.min_m + short * (dist - cfg.min_m), reading)
    visible = cos_tilt >= math.cos(math.radians(cfg.max_tilt_deg))
    valid = visible & ~dropped & (reading >= cfg.min_m) & (reading <= cfg.max_m) & np.isfinite(dist)
    return RangeStream(t_s=kin.t_s, range_m=np.where(valid, reading, np.nan))
