"""Simulated scenarios: the paper's outdoor flight and a short flight (docs/design.md section 12).

``simulate(scenario, seed)`` returns a :class:`uavpose.dataset.Dataset` with imu, mag, range, vo,
truth (at the IMU instants) and calibration; ``meta`` carries the truth the sensors do not:
``scale_truth``, ``T_WV_truth``, ``ground_z_m``, the phase times. Same seed, same bytes: each sensor
draws from its own generator seeded by ``(seed, stream)``. Every sensor samples at instants of
the 200 Hz IMU grid (rates must divide the IMU rate).

``paper-outdoor`` mirrors the paper's experiment: 6 s static on the ground (initial yaw 30 deg),
a vertical take-off to 3 m in 5 s (constant climb between short ramps: 8-10 height pairs of
0.5 s), a yaw turn to north in hover, then ~150 m at 5-8 m height, mostly northward with
turns and speed changes between 1 and 2.5 m/s; 130 s in all. ``short-flight`` (30 s) has the same
start and a short low flight within the range sensor's reach, for NEES tests.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import to_dict
from ..dataset import Calibration, CameraModel, Dataset
from ..errors import ConfigError
from .config import SimConfig, TrajectoryConfig, noise_free as _noise_free
from .flight import flight_kinematics
from .sensors import imu_noise_of, simulate_imu, simulate_mag, simulate_range
from .trajectory import Kinematics, sample_times, truth_of
from .vo_emulator import simulate_vo

_STREAM_IMU, _STREAM_MAG, _STREAM_RANGE, _STREAM_VO = 1, 2, 3, 4

# Take-off: 0.6 s ramps around a constant 0.68 m/s climb: 0.68 * (5 - 0.6) = 2.99 m in 5 s.
_TAKEOFF_CLIMB = ((0.0, 0.0), (6.0, 0.0), (6.6, 0.68), (10.4, 0.68), (11.0, 0.0))

_PAPER_OUTDOOR = TrajectoryConfig(
    duration_s=130.0,
    static_s=6.0,
    takeoff_end_s=11.0,
    speed_knots=(
        (0.0, 0.0), (17.0, 0.0), (21.0, 1.5), (36.0, 1.5), (40.0, 1.8), (56.0, 1.8), (60.0, 1.0),
        (78.0, 1.0), (82.0, 2.5), (90.0, 2.5), (95.0, 1.0), (118.0, 1.0), (124.0, 0.0),
    ),
    yaw_knots_deg=(
        (0.0, 30.0), (12.0, 30.0), (16.0, 90.0), (30.0, 90.0), (35.0, 105.0), (46.0, 105.0),
        (54.0, 78.0), (66.0, 78.0), (71.0, 95.0), (90.0, 95.0), (96.0, 80.0), (112.0, 80.0),
        (117.0, 92.0),
    ),
    climb_knots=_TAKEOFF_CLIMB + (
        (18.0, 0.0), (20.0, 0.5), (24.0, 0.5), (26.0, 0.0),  # +3 m -> 6 m
        (62.0, 0.0), (64.0, 0.4), (67.0, 0.4), (69.0, 0.0),  # +2 m -> 8 m
        (100.0, 0.0), (102.0, -0.4), (105.0, -0.4), (107.0, 0.0),  # -2 m -> 6 m
    ),
)

_SHORT_FLIGHT = TrajectoryConfig(
    duration_s=30.0,
    static_s=6.0,
    takeoff_end_s=11.0,
    speed_knots=((0.0, 0.0), (13.0, 0.0), (16.0, 1.5), (23.0, 1.5), (25.0, 0.8), (27.0, 0.8), (29.0, 0.0)),
    yaw_knots_deg=((0.0, 30.0), (11.5, 30.0), (14.0, 60.0), (18.0, 60.0), (21.0, 120.0), (26.0, 120.0), (28.0, 90.0)),
    climb_knots=_TAKEOFF_CLIMB + ((19.0, 0.0), (20.0, -0.3), (22.0, -0.3), (23.0, 0.0)),
)

SCENARIOS: dict[str, TrajectoryConfig] = {"paper-outdoor": _PAPER_OUTDOOR, "short-flight": _SHORT_FLIGHT}


def default_config(scenario: str = "paper-outdoor") -> SimConfig:
    """The default :class:`SimConfig` of a named scenario; unknown names are a ConfigError."""
    if scenario not in SCENARIOS:
        raise ConfigError(f"sim.scenario: unknown scenario {scenario!r}; known: {sorted(SCENARIOS)}")
    return SimConfig(trajectory=SCENARIOS[scenario])


def _stride(imu_rate_hz: float, rate_hz: float, name: str) -> int:
    ratio = imu_rate_hz / rate_hz
    if rate_hz <= 0.0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ConfigError(f"sim.{name}.rate_hz: {rate_hz} Hz must divide the IMU rate {imu_rate_hz} Hz")
    return int(round(ratio))


def _subset(kin: Kinematics, idx: np.ndarray) -> Kinematics:
    return Kinematics(*(getattr(kin, f.name)[idx] for f in dataclasses.fields(Kinematics)))


def _check_static(kin: Kinematics, static_s: float) -> None:
    still = kin.t_s <= static_s
    moving = np.abs(kin.v_W[still]).max(initial=0.0) + np.abs(kin.omega_B[still]).max(initial=0.0)
    if moving > 0.0:
        raise ConfigError(f"sim.trajectory: the body moves before static_s = {static_s} s; knots must hold still")


def _rng(seed: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), stream]))


def _calibration(cfg: SimConfig) -> Calibration:
    cam = cfg.camera
    return Calibration(
        T_BC=np.array(cam.T_BC, dtype=float),
        T_BR=np.array(cam.T_BR, dtype=float),
        camera=CameraModel(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy),
        imu_noise=imu_noise_of(cfg.imu),
        range_min_m=cfg.range.min_m,
        range_max_m=cfg.range.max_m,
        mag_inclination_rad=float(np.radians(cfg.mag.inclination_deg)),
        mag_declination_rad=float(np.radians(cfg.mag.declination_deg)),
    )


def simulate(scenario: str = "paper-outdoor", seed: int = 0, config: SimConfig | None = None, noise_free: bool = False) -> Dataset:
    """Simulate a scenario (docs/design.md section 12). ``config`` overrides the scenario's default
    tree; ``noise_free=True`` switches every random error off (:func:`uavpose.sim.config.noise_free`)."""
    cfg = default_config(scenario) if config is None else config
    if scenario not in SCENARIOS:
        raise ConfigError(f"sim.scenario: unknown scenario {scenario!r}; known: {sorted(SCENARIOS)}")
    if noise_free:
        cfg = _noise_free(cfg)
    traj = cfg.trajectory
    ground_z_m = -traj.imu_height_m
    t = sample_times(traj.duration_s, cfg.imu.rate_hz)
    kin = flight_kinematics(traj, t, cfg.gravity_m_s2)
    _check_static(kin, traj.static_s)

    imu, b_a, b_g = simulate_imu(kin, cfg.imu, cfg.gravity_m_s2, _rng(seed, _STREAM_IMU))
    calib = _calibration(cfg)
    mag_idx = np.arange(0, len(t), _stride(cfg.imu.rate_hz, cfg.mag.rate_hz, "mag"))
    mag = simulate_mag(_subset(kin, mag_idx), cfg.mag, _rng(seed, _STREAM_MAG))
    range_idx = np.arange(0, len(t), _stride(cfg.imu.rate_hz, cfg.range.rate_hz, "range"))
    rng_stream = simulate_range(_subset(kin, range_idx), cfg.range, calib.T_BR, ground_z_m, _rng(seed, _STREAM_RANGE))
    vo_stride = _stride(cfg.imu.rate_hz, cfg.vo.rate_hz, "vo")
    if cfg.vo.start not in ("takeoff", "zero"):
        raise ConfigError(f"sim.vo.start: expected 'takeoff' or 'zero', got {cfg.vo.start!r}")
    vo_start = 0 if cfg.vo.start == "zero" else int(np.ceil(traj.static_s * cfg.imu.rate_hz / vo_stride - 1e-9)) * vo_stride
    vo_idx = np.arange(vo_start, len(t), vo_stride)
    vo, T_WV = simulate_vo(_subset(kin, vo_idx), cfg.vo, calib.T_BC, _rng(seed, _STREAM_VO))

    phases = {"static": [0.0, traj.static_s], "takeoff": [traj.static_s, traj.takeoff_end_s], "flight": [traj.takeoff_end_s, float(t[-1])]}
    meta = {
        "simulated": True,
        "scenario": scenario,
        "seed": int(seed),
        "noise_free": bool(noise_free),
        "scale_truth": cfg.vo.scale_truth,
        "T_WV_truth": T_WV.tolist(),
        "ground_z_m": ground_z_m,
        "gravity_m_s2": cfg.gravity_m_s2,
        "vo_start_s": float(t[vo_start]),
        "vo_time_offset_s": float(cfg.vo.time_offset_s),  # t_d: a VO pose stamped t shows the body at t + t_d
        "phases": phases,
        "path_length_m": float(np.linalg.norm(np.diff(kin.p_W, axis=0), axis=1).sum()),
        "config": to_dict(cfg),
    }
    return Dataset(
        imu=imu,
        calib=calib,
        mag=mag,
        range=rng_stream,
        vo=vo,
        truth=truth_of(kin, b_a, b_g),
        name=f"sim-{scenario}-seed{seed}",
        meta=meta,
    )


def sim_metadata(dataset: Dataset) -> dict:
    """The simulator's truth that the sensors do not carry (scale, T_WV, ground, phases)."""
    keys = ("scenario", "seed", "scale_truth", "T_WV_truth", "ground_z_m", "vo_start_s", "vo_time_offset_s", "phases",
            "path_length_m")
    return {k: dataset.meta[k] for k in keys if k in dataset.meta}
