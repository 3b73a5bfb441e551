"""Initial alignment (docs/design.md section 5; the paper's (P1)-(P5)).

1. :func:`find_static_window`: the first run of static windows at least ``min_static_s`` long.
2. :func:`coarse_alignment`: roll and pitch from gravity (P1, P2), yaw by TRIAD with the magnetic
   field (replaces the paper's tilt-compensated heading (P3)-(P5), which has sign errors).
3. :func:`fine_alignment`: the ESKF over the window with zero-velocity, fixed-position and
   magnetometer-heading updates; it returns the filter that the pipeline continues with.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import AlignConfig, Config
from .dataset import ImuStream, MagStream
from .errors import InputError
from .filter.eskf import Eskf, Idx, NominalState
from .geometry import rot_to_quat
from .models.mag import mag_heading_model
from .models.zupt import fixed_position_model, zero_velocity_model


@dataclass(frozen=True)
class StaticWindow:
    t_start_s: float
    t_end_s: float
    in_motion: bool = False  # no static window: a low-dynamics stretch (uavpose.align_motion)
    vibrating: bool = False  # still once vibration is averaged out (uavpose.align_motion)


@dataclass(frozen=True)
class AlignmentResult:
    """What alignment hands the EKF. ``filter`` is positioned at ``window.t_end_s``."""

    window: StaticWindow
    R_WB_coarse: np.ndarray
    filter: Eskf
    used_magnetometer: bool


def static_thresholds(cfg: Config) -> tuple[float, float]:
    """Accelerometer-norm std and gyro-norm mean thresholds, from the noise densities (docs/design.md 5.1).

    White noise of density sigma at rate f has per-sample std sigma*sqrt(f); ``acc_std_factor``
    and ``gyro_mean_factor`` multiples of that (never below the documented floors) allow for
    vibration and the gyro's turn-on bias.
    """
    a = cfg.align
    rate = cfg.imu.rate_hz
    acc_thr = max(a.acc_std_floor_m_s2, a.acc_std_factor * cfg.imu.accelerometer_noise_density * np.sqrt(rate))
    gyro_thr = max(a.gyro_mean_floor_rad_s, a.gyro_mean_factor * cfg.imu.gyroscope_noise_density * np.sqrt(rate) * np.sqrt(3.0))
    return acc_thr, gyro_thr


def not_static_because(imu: ImuStream, window: StaticWindow, cfg: Config) -> str | None:
    """Why the IMU is not still over ``window`` (a window the user gave), or None when it is: one
    shorter than ``align.window_s``, an accelerometer norm that varies or is not gravity, a gyro
    rate that varies (the detector's thresholds, docs/design.md 5.1). A steady gyro rate is not
    refused: given a window, a large turn-on bias is the user's to know."""
    a = cfg.align
    if window.t_end_s - window.t_start_s < a.window_s:
        return f"{window.t_end_s - window.t_start_s:.3f} s is shorter than align.window_s ({a.window_s} s)"
    i0, i1 = np.searchsorted(imu.t_s, [window.t_start_s, window.t_end_s])
    if i1 - i0 < 3:
        return f"it holds {i1 - i0} IMU samples"
    acc_thr, gyro_thr = static_thresholds(cfg)
    an = np.linalg.norm(imu.acc_m_s2[i0:i1], axis=1)
    gyro_std = float(np.linalg.norm(imu.gyro_rad_s[i0:i1] - imu.gyro_rad_s[i0:i1].mean(axis=0), axis=1).mean())
    if an.std() >= acc_thr:
        return f"the accelerometer norm varies by {an.std():.3g} m/s^2 (std; still below {acc_thr:.3g})"
    if abs(an.mean() - cfg.filter.gravity_m_s2) >= a.acc_norm_tol_m_s2:
        return (f"the accelerometer norm is {an.mean():.3f} m/s^2, not gravity ({cfg.filter.gravity_m_s2} "
                f"+- {a.acc_norm_tol_m_s2}): wrong units, or not at rest")
    if gyro_std >= gyro_thr:
        return f"the gyro rate varies by {gyro_std:.3g} rad/s (mean deviation; still below {gyro_thr:.3g}): moving"
    return None


def first_static_run(t: np.ndarray, window_s: float, min_static_s: float, is_static,
                     origin_s: float | None = None) -> StaticWindow | None:
    """The first run of sliding windows (step a quarter window) for which ``is_static(i0, i1)``
    holds on the samples ``[i0, i1)``, lasting ``min_static_s``; None if there is none.
    ``origin_s``: the windows start on the grid of a longer record beginning then (``t`` is its
    tail: the same windows as the whole record's from ``t[0]`` on); default ``t[0]``."""
    run_start = run_end = None
    starts = np.arange(t[0] if origin_s is None else origin_s, t[-1] - window_s + 1e-9, window_s / 4.0)
    for s in starts[starts >= t[0]] if origin_s is not None else starts:
        i0, i1 = np.searchsorted(t, [s, s + window_s])
        if i1 - i0 >= 3 and is_static(i0, i1):
            run_start = s if run_start is None else run_start
            run_end = s + window_s
        elif run_start is not None:
            if run_end - run_start >= min_static_s:
                return StaticWindow(float(run_start), float(run_end))
            run_start = None
    if run_start is not None and run_end - run_start >= min_static_s:
        return StaticWindow(float(run_start), float(run_end))
    return None


def find_static_window(imu: ImuStream, cfg: Config, origin_s: float | None = None) -> StaticWindow:
    """First run of static sliding windows (step a quarter window) lasting ``min_static_s``;
    ``origin_s``: ``imu`` is the tail of a record that began then (:func:`first_static_run`)."""
    a: AlignConfig = cfg.align
    acc_thr, gyro_thr = static_thresholds(cfg)
    acc_norm = np.linalg.norm(imu.acc_m_s2, axis=1)
    gyro_norm = np.linalg.norm(imu.gyro_rad_s, axis=1)

    def static(i0: int, i1: int) -> bool:
        an = acc_norm[i0:i1]
        return bool(an.std() < acc_thr and gyro_norm[i0:i1].mean() < gyro_thr
                    and abs(an.mean() - cfg.filter.gravity_m_s2) < a.acc_norm_tol_m_s2)

    window = first_static_run(imu.t_s, a.window_s, a.min_static_s, static, origin_s)
    if window is not None:
        return window
    raise InputError(
        f"imu: no static window of {a.min_static_s} s found (thresholds: acc-norm std {acc_thr:.3g} m/s^2, "
        f"gyro-norm mean {gyro_thr:.3g} rad/s){_units_hint(acc_norm, gyro_norm, gyro_thr, cfg)}; give one with "
        "--align-window T0 T1"
    )


def _units_hint(acc_norm: np.ndarray, gyro_norm: np.ndarray, gyro_thr: float, cfg: Config) -> str:
    """What in the data says its units are wrong: an accelerometer norm far from gravity, a gyro
    that turns faster than a hand can turn it for the whole recording."""
    g, hints = cfg.filter.gravity_m_s2, []
    acc_med, gyro_med = float(np.median(acc_norm)), float(np.median(gyro_norm))
    if not 0.5 * g < acc_med < 2.0 * g:
        hints.append(f"the accelerometer norm's median is {acc_med:.3g} m/s^2, not about {g} (units not m/s^2?)")
    if gyro_med > 10.0 * gyro_thr:
        hints.append(f"the gyro norm's median {gyro_med:.3g} rad/s is {gyro_med / gyro_thr:.0f} times the threshold "
                     "(units deg/s, not rad/s? or a turn-on bias: raise align.gyro_mean_floor_rad_s)")
    return "; " + "; ".join(hints) if hints else ""


def world_field_direction(inclination_rad: float, declination_rad: float) -> np.ndarray:
    """``m_W = [cos I sin D, cos I cos D, -sin I]`` in ENU (docs/design.md 5.2)."""
    ci = np.cos(inclination_rad)
    return np.array([ci * np.sin(declination_rad), ci * np.cos(declination_rad), -np.sin(inclination_rad)])


def _triad(u1: np.ndarray, u2: np.ndarray) -> np.ndarray:
    r1 = u1 / np.linalg.norm(u1)
    r2 = np.cross(r1, u2)
    n = np.linalg.norm(r2)
    if n < 1e-6:
        raise InputError("mag: field parallel to gravity; heading undefined")
    r2 /= n
    return np.column_stack([r1, r2, np.cross(r1, r2)])


def coarse_alignment(
    f_mean_B: np.ndarray, m_mean_B: np.ndarray | None, inclination_rad: float | None = None, declination_rad: float = 0.0
) -> np.ndarray:
    """``R_WB`` from the mean specific force and (optionally) the mean field (docs/design.md 5.2).

    With a field: TRIAD on (up, field). ``inclination_rad`` None takes the inclination the
    measurement itself shows (the angle between field and horizontal), so only the declination
    is needed. Without a field: roll (P1) and pitch (P2), yaw 0.
    """
    u_B = f_mean_B / np.linalg.norm(f_mean_B)
    if m_mean_B is None:
        roll = np.arctan2(f_mean_B[1], f_mean_B[2])
        pitch = np.arctan2(-f_mean_B[0], np.hypot(f_mean_B[1], f_mean_B[2]))
        cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
        return np.array([[cp, sp * sr, sp * cr], [0.0, cr, -sr], [-sp, cp * sr, cp * cr]])
    if inclination_rad is None:
        m_unit = m_mean_B / np.linalg.norm(m_mean_B)
        inclination_rad = float(np.arcsin(np.clip(-(m_unit @ u_B), -1.0, 1.0)))
    m_W = world_field_direction(inclination_rad, declination_rad)
    return _triad(np.array([0.0, 0.0, 1.0]), m_W) @ _triad(u_B, m_mean_B).T


def fine_alignment(
    imu: ImuStream,
    mag: MagStream | None,
    window: StaticWindow,
    cfg: Config,
    inclination_rad: float | None = None,
    declination_rad: float = 0.0,
) -> AlignmentResult:
    """Coarse alignment over the window, then the ESKF through it with ZUPT, fixed position and
    magnetometer heading (docs/design.md 5.3). The returned filter sits at the window's last sample."""
    i0, i1 = np.searchsorted(imu.t_s, [window.t_start_s, window.t_end_s])
    i1 = max(i1, i0 + 2)
    f_mean = imu.acc_m_s2[i0:i1].mean(axis=0)
    use_mag = mag is not None and cfg.align.use_magnetometer
    m_mean = None
    mag_idx = np.array([], dtype=int)
    if use_mag:
        j0, j1 = np.searchsorted(mag.t_s, [window.t_start_s, window.t_end_s])
        if j1 - j0 < 1:
            use_mag = False
        else:
            m_mean = mag.field_B[j0:j1].mean(axis=0)
            mag_idx = np.arange(j0, j1)
    R0 = coarse_alignment(f_mean, m_mean, inclination_rad, declination_rad)
    b_g0 = imu.gyro_rad_s[i0:i1].mean(axis=0)  # static: the mean rate is the gyro bias
    a = cfg.align
    x0 = NominalState(np.zeros(3), rot_to_quat(R0), np.zeros(3), np.zeros(3), b_g0)
    P0 = np.zeros((15, 15))
    tilt_sigma = np.radians(2.0)
    P0[Idx.p, Idx.p] = np.eye(3) * 1e-6
    P0[Idx.v, Idx.v] = np.eye(3) * 1e-6
    P0[Idx.theta, Idx.theta] = np.diag([tilt_sigma**2, tilt_sigma**2, np.radians(10.0 if use_mag else 0.1) ** 2])
    P0[Idx.ba, Idx.ba] = np.eye(3) * a.initial_ba_sigma_m_s2**2
    P0[Idx.bg, Idx.bg] = np.eye(3) * a.initial_bg_sigma_rad_s**2
    kf = Eskf(
        x0, P0, float(imu.t_s[i0]), imu.gyro_rad_s[i0], imu.acc_m_s2[i0], imu=cfg.imu,
        gravity_m_s2=cfg.filter.gravity_m_s2, gate_probability=cfg.filter.gate_probability,
    )
    zupt_every = max(1, int(round(cfg.imu.rate_hz / 20.0)))  # 20 Hz pseudo-measurements
    sigma_v = cfg.imu.accelerometer_noise_density * np.sqrt(cfg.imu.rate_hz) * 0.05
    # Static: the pseudo-measurements and the heading are applied every `zupt_every` samples
    # (20 Hz), the IMU in between through the compiled batch prediction.
    mag_field = mag.field_B[mag_idx] if use_mag else np.empty((0, 3))
    mag_times = mag.t_s[mag_idx] if use_mag else np.array([])
    for k0 in range(i0 + 1, i1, zupt_every):
        k1 = min(k0 + zupt_every, i1)
        kf.predict_batch(imu.t_s[k0:k1], imu.gyro_rad_s[k0:k1], imu.acc_m_s2[k0:k1])
        kf.update(*zero_velocity_model(kf.x, max(sigma_v, 1e-3)), kind="zupt", gate=False)
        kf.update(*fixed_position_model(kf.x, np.zeros(3), 1e-3), kind="static_position", gate=False)
        if use_mag and (k0 - i0 - 1) % (2 * zupt_every) == 0:  # heading at 10 Hz
            j = int(np.searchsorted(mag_times, kf.t_s))
            j = min(j, len(mag_times) - 1)
            kf.update(*mag_heading_model(kf.x, mag_field[j], declination_rad, a.mag_heading_sigma_rad), kind="mag_heading")
    # W's origin is the body at alignment: the pinned position is exactly zero.
    return AlignmentResult(window, R0, kf, bool(use_mag))
