"""Alignment without a static window (docs/design.md 5.4): logs often start armed, carried or in
the hand.

:func:`find_alignment_window` takes the static window when there is one; otherwise, unless
``align.in_motion`` is false or the data look like wrong units, the window of
``align.motion_window_s`` with the steadiest accelerometer norm (near gravity) within the first
``align.motion_search_s``, flagged ``in_motion``. :func:`align` dispatches to the static
alignment or to :func:`moving_alignment`: the specific force and the field of the window,
rotated by the gyro into the body at the window's start, give roll, pitch and yaw there (the
mean linear acceleration over the window is taken as zero); the filter then starts with wide
priors on tilt, velocity and gyro bias and is propagated through the window without updates.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .align import (AlignmentResult, StaticWindow, coarse_alignment, find_static_window, fine_alignment,
                    first_static_run, static_thresholds)
from .config import Config
from .dataset import ImuStream, MagStream
from .errors import InputError
from .filter.eskf import Eskf, Idx, NominalState
from .geometry import rot_to_quat, so3_exp


def low_dynamics_window(imu: ImuStream, cfg: Config) -> StaticWindow:
    """The window of ``align.motion_window_s`` whose accelerometer norm is steadiest, its mean
    within ``align.acc_norm_tol_m_s2`` of gravity, among those starting in the first
    ``align.motion_search_s`` (step a quarter window)."""
    a, g = cfg.align, cfg.filter.gravity_m_s2
    t = imu.t_s
    norm = np.linalg.norm(imu.acc_m_s2, axis=1)
    best, best_std = None, np.inf
    for s in np.arange(t[0], min(t[0] + a.motion_search_s, t[-1] - a.motion_window_s) + 1e-9, a.motion_window_s / 4.0):
        i0, i1 = np.searchsorted(t, [s, s + a.motion_window_s])
        if i1 - i0 < 3:
            continue
        an = norm[i0:i1]
        if abs(an.mean() - g) < a.acc_norm_tol_m_s2 and an.std() < best_std:
            best, best_std = s, float(an.std())
    if best is None:
        raise InputError(f"imu: no static window, and no stretch of {a.motion_window_s} s in the first "
                         f"{a.motion_search_s} s whose accelerometer norm averages gravity within "
                         f"{a.acc_norm_tol_m_s2} m/s^2 to align in motion; give one with --align-window T0 T1")
    return StaticWindow(float(best), float(best + a.motion_window_s), in_motion=True)


def vibrating_static_window(imu: ImuStream, cfg: Config) -> StaticWindow | None:
    """The first static run once vibration is averaged out: the static detector's tests on the
    means over ``align.vibration_block_s``, with the gyro's steadiness (mean deviation of its block
    means) for its mean, and the mean rate below ``align.max_gyro_bias_rad_s`` (a turn-on bias)."""
    a, g = cfg.align, cfg.filter.gravity_m_s2
    acc_thr, gyro_thr = static_thresholds(cfg)
    b = max(1, int(round(a.vibration_block_s * cfg.imu.rate_hz)))

    def static(i0: int, i1: int) -> bool:
        n = (i1 - i0) // b * b
        if n < 3 * b:
            return False
        acc = imu.acc_m_s2[i0:i0 + n].reshape(-1, b, 3).mean(axis=1)
        gyro = imu.gyro_rad_s[i0:i0 + n].reshape(-1, b, 3).mean(axis=1)
        an = np.linalg.norm(acc, axis=1)
        bias = gyro.mean(axis=0)
        return bool(an.std() < acc_thr and abs(an.mean() - g) < a.acc_norm_tol_m_s2
                    and np.linalg.norm(gyro - bias, axis=1).mean() < gyro_thr and np.linalg.norm(bias) < a.max_gyro_bias_rad_s)

    w = first_static_run(imu.t_s, a.window_s, a.min_static_s, static)
    return None if w is None else dataclasses.replace(w, vibrating=True)


def still_but_turning(imu: ImuStream, cfg: Config) -> bool:
    """Whether the accelerometer alone shows a static window: then what the gyro shows is a turn-on
    bias or the wrong units (the static detector's refusal and its hint stand), not motion."""
    no_gyro_test = dataclasses.replace(cfg, align=dataclasses.replace(cfg.align, gyro_mean_floor_rad_s=np.inf))
    try:
        find_static_window(imu, no_gyro_test)
    except InputError:
        return False
    return True


def find_alignment_window(imu: ImuStream, cfg: Config) -> StaticWindow:
    """The static window, or (module docstring) the in-motion one. The static detector's refusal
    stands when ``align.in_motion`` is false, when the accelerometer alone is still
    (:func:`still_but_turning`) and when no stretch averages gravity (wrong units?)."""
    try:
        return find_static_window(imu, cfg)
    except InputError as static_refusal:
        if (w := vibrating_static_window(imu, cfg)) is not None:
            return w
        if not cfg.align.in_motion or still_but_turning(imu, cfg):
            raise
        try:
            return low_dynamics_window(imu, cfg)
        except InputError:
            raise static_refusal from None


def body_rotations(imu: ImuStream, i0: int, i1: int) -> np.ndarray:
    """``R_{B0 Bk}`` for k in [i0, i1): each sample's body in the body at sample i0 (gyro
    integrated, rate held over each step)."""
    R = np.empty((i1 - i0, 3, 3))
    R[0] = np.eye(3)
    dt = np.diff(imu.t_s[i0:i1])
    for k in range(1, i1 - i0):
        R[k] = R[k - 1] @ so3_exp(imu.gyro_rad_s[i0 + k - 1] * dt[k - 1])
    return R


def moving_alignment(imu: ImuStream, mag: MagStream | None, window: StaticWindow, cfg: Config,
                     inclination_rad: float | None = None, declination_rad: float = 0.0) -> AlignmentResult:
    """Attitude at the window's start from its gyro-rotated mean specific force and field; the
    filter propagated through the window (module docstring)."""
    i0, i1 = np.searchsorted(imu.t_s, [window.t_start_s, window.t_end_s])
    i1 = max(i1, i0 + 2)
    R = body_rotations(imu, i0, i1)
    f0 = np.einsum("kij,kj->i", R, imu.acc_m_s2[i0:i1]) / (i1 - i0)
    use_mag = mag is not None and cfg.align.use_magnetometer
    m0 = None
    if use_mag:
        j0, j1 = np.searchsorted(mag.t_s, [window.t_start_s, window.t_end_s])
        use_mag = j1 > j0
        if use_mag:
            k = np.clip(np.searchsorted(imu.t_s, mag.t_s[j0:j1]) - i0, 0, i1 - i0 - 1)
            m0 = np.einsum("kij,kj->i", R[k], mag.field_B[j0:j1]) / (j1 - j0)
    R0 = coarse_alignment(f0, m0, inclination_rad, declination_rad)
    a = cfg.align
    P0 = np.zeros((15, 15))
    P0[Idx.p, Idx.p] = np.eye(3) * 1e-6  # W's origin is the body at the window's start
    P0[Idx.v, Idx.v] = np.eye(3) * a.motion_velocity_sigma_m_s**2
    P0[Idx.theta, Idx.theta] = np.diag([a.motion_tilt_sigma_rad**2] * 2 + [np.radians(10.0 if use_mag else 0.1) ** 2])
    P0[Idx.ba, Idx.ba] = np.eye(3) * a.initial_ba_sigma_m_s2**2
    P0[Idx.bg, Idx.bg] = np.eye(3) * a.initial_bg_sigma_rad_s**2
    x0 = NominalState(np.zeros(3), rot_to_quat(R0), np.zeros(3), np.zeros(3), np.zeros(3))
    kf = Eskf(x0, P0, float(imu.t_s[i0]), imu.gyro_rad_s[i0], imu.acc_m_s2[i0], imu=cfg.imu,
              gravity_m_s2=cfg.filter.gravity_m_s2, gate_probability=cfg.filter.gate_probability)
    kf.predict_batch(imu.t_s[i0 + 1:i1], imu.gyro_rad_s[i0 + 1:i1], imu.acc_m_s2[i0 + 1:i1])
    return AlignmentResult(window, R0, kf, bool(use_mag))


def align(imu: ImuStream, mag: MagStream | None, window: StaticWindow, cfg: Config,
          inclination_rad: float | None = None, declination_rad: float = 0.0) -> AlignmentResult:
    """:func:`uavpose.align.fine_alignment` on a static window, :func:`moving_alignment` on one in motion."""
    run = moving_alignment if window.in_motion else fine_alignment
    return run(imu, mag, window, cfg, inclination_rad, declination_rad)


def as_window(align_window: StaticWindow | tuple[float, float]) -> StaticWindow:
    """A window given as (t0, t1) is static; a :class:`StaticWindow` keeps its flag."""
    if isinstance(align_window, StaticWindow):
        return align_window
    return StaticWindow(*(float(v) for v in align_window))


__all__ = ["align", "as_window", "body_rotations", "find_alignment_window", "low_dynamics_window", "moving_alignment"]
