"""Stillness anywhere (docs/design.md 5.5): a causal detector of the IMU being still, relative to
the alignment window's own noise floor, and the updates fused while it holds: zero velocity and,
optionally, zero angular rate (the mean gyro reading is its bias). Counted as the ``zupt`` stream."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config import Config, StillConfig
from ..dataset import ImuStream
from ..filter.eskf import Eskf, Idx
from ..models.zupt import zero_rate_model, zero_velocity_model
from .counts import StreamCounts, fuse_or_refuse


@dataclass(frozen=True)
class StillFloor:
    """What "still" looked like in the alignment window: the per-sample scatter of the
    accelerometer vector [m/s^2] and of the gyro about its bias [rad/s], the mean |f| [m/s^2] and
    the gyro bias [rad/s] the detector measures against."""

    acc_scatter_m_s2: float
    gyro_scatter_rad_s: float
    acc_norm_m_s2: float
    gyro_bias_rad_s: np.ndarray
    source: str  # "alignment window" or "noise densities" (an in-motion alignment)

    def thresholds(self, sc: StillConfig) -> tuple[float, float]:
        """(acc scatter, gyro scatter) below which a window is still."""
        return (max(sc.factor * self.acc_scatter_m_s2, sc.acc_floor_m_s2),
                max(sc.factor * self.gyro_scatter_rad_s, sc.gyro_floor_rad_s))


def _scatter(v: np.ndarray, about: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((v - about) ** 2, axis=1))))


def still_floor(imu: ImuStream, t_start_s: float, t_end_s: float, in_motion: bool, gyro_bias_rad_s: np.ndarray,
                cfg: Config) -> StillFloor:
    """The floor from the alignment window ``[t_start_s, t_end_s]``; after an in-motion alignment
    (no still stretch to learn from) from the configured noise densities at the IMU rate."""
    i0, i1 = np.searchsorted(imu.t_s, [t_start_s, t_end_s])
    if in_motion or i1 - i0 < 3:
        per = np.sqrt(cfg.imu.rate_hz * 3.0)
        return StillFloor(cfg.imu.accelerometer_noise_density * per, cfg.imu.gyroscope_noise_density * per,
                          cfg.filter.gravity_m_s2, np.asarray(gyro_bias_rad_s, float), "noise densities")
    acc, gyro = imu.acc_m_s2[i0:i1], imu.gyro_rad_s[i0:i1]
    return StillFloor(_scatter(acc, acc.mean(axis=0)), _scatter(gyro, gyro.mean(axis=0)),
                      float(np.linalg.norm(acc.mean(axis=0))), np.asarray(gyro_bias_rad_s, float), "alignment window")


def _window_sums(v: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Per sample k >= n-1: the sums of ``v`` and of ``|v|^2`` over samples ``(k-n, k]``."""
    c = np.vstack([np.zeros((1, v.shape[1])), np.cumsum(v, axis=0)])
    c2 = np.r_[0.0, np.cumsum(np.sum(v * v, axis=1))]
    return c[n:] - c[:-n], c2[n:] - c2[:-n]


def still_mask(imu: ImuStream, floor: StillFloor, cfg: Config) -> tuple[np.ndarray, np.ndarray]:
    """Per IMU sample: whether the window of samples ending there (causal: this sample and the
    ones before it, ``still.window_s`` long) is still, and the window's mean gyro reading [rad/s].

    Still: the accelerometer vector's scatter and the gyro's RMS about the alignment's bias below
    ``still.factor`` times the floor's (never below ``acc_floor_m_s2``, ``gyro_floor_rad_s``), and
    the mean |f| within ``acc_norm_tol_m_s2`` of the floor's (so a steady turn or a steady push is
    not still); the window may not span more than 1.5 ``window_s`` (a gap in the IMU)."""
    sc = cfg.still
    n_all = len(imu)
    n = max(3, int(round(sc.window_s * cfg.imu.rate_hz)))
    mask, gyro_mean = np.zeros(n_all, bool), np.full((n_all, 3), np.nan)
    if n_all < n:
        return mask, gyro_mean
    acc_thr, gyro_thr = floor.thresholds(sc)
    ref = np.array([0.0, 0.0, floor.acc_norm_m_s2])  # centred for the sums' precision
    s_a, s_a2 = _window_sums(imu.acc_m_s2 - ref, n)
    mean_a = s_a / n
    acc_scatter = np.sqrt(np.maximum(s_a2 / n - np.sum(mean_a**2, axis=1), 0.0))
    s_g, s_g2 = _window_sums(imu.gyro_rad_s - floor.gyro_bias_rad_s, n)
    gyro_rms = np.sqrt(np.maximum(s_g2 / n, 0.0))
    acc_norm = np.linalg.norm(mean_a + ref, axis=1)
    span = imu.t_s[n - 1:] - imu.t_s[: n_all - n + 1]
    ok = ((acc_scatter < acc_thr) & (gyro_rms < gyro_thr) & (np.abs(acc_norm - floor.acc_norm_m_s2) < sc.acc_norm_tol_m_s2)
          & (span <= 1.5 * sc.window_s))
    mask[n - 1:] = ok
    gyro_mean[n - 1:] = s_g / n + floor.gyro_bias_rad_s
    return mask, gyro_mean


def still_update_rows(t_s: np.ndarray, mask: np.ndarray, t_from_s: float, period_s: float) -> np.ndarray:
    """The still samples after ``t_from_s`` at which an update is made: the first of each ``period_s``."""
    idx = np.flatnonzero(mask & (t_s > t_from_s))
    if not len(idx):
        return idx
    bucket = np.floor((t_s[idx] - t_from_s) / period_s + 1e-6).astype(np.int64)
    return idx[np.r_[True, np.diff(bucket) > 0]]


def stillness_enabled(cfg: Config, has_vo: bool, has_range: bool) -> tuple[bool, str]:
    """Whether stillness updates run (``still.mode``), and why."""
    mode = cfg.still.mode
    if mode == "on":
        return True, "still.mode is on"
    if mode == "off":
        return False, "still.mode is off"
    if has_vo or has_range:
        return False, "still.mode auto: the position is aided (VO or range)"
    return True, "still.mode auto: the position is otherwise unaided"


class StillAiding:
    """The updates while still; ``sigma_rate`` is the zero-rate noise: the floor's gyro scatter over
    the samples of one update period (the windows overlap; a period's samples are the new ones)."""

    def __init__(self, cfg: Config, floor: StillFloor | None) -> None:
        self.cfg = cfg
        sc = cfg.still
        per = max(1.0, sc.period_s * cfg.imu.rate_hz)
        g = floor.gyro_scatter_rad_s if floor is not None else 0.0
        self.sigma_rate = max(g / np.sqrt(per), sc.gyro_floor_rad_s / np.sqrt(per), 1e-6)

    def moving(self, kf: Eskf) -> bool:
        """The filter's speed above ``still.max_speed_m_s`` and ``still.moving_sigmas`` times its
        largest velocity sigma: sure it moves."""
        sc = self.cfg.still
        speed = float(np.linalg.norm(kf.x.v_WB))
        sigma = float(np.sqrt(max(np.max(np.diag(kf.P)[Idx.v]), 0.0)))
        return speed > max(sc.max_speed_m_s, sc.moving_sigmas * sigma)

    def fuse(self, kf: Eskf, gyro_mean_rad_s: np.ndarray, counts: StreamCounts) -> None:
        """One stillness update at the filter's time: zero velocity, then (``gyro_bias_update``) zero rate."""
        sc = self.cfg.still
        if self.moving(kf):  # a still-looking IMU in a filter sure it moves: a steady cruise
            counts.unused += 1
            return
        rec = fuse_or_refuse(kf, zero_velocity_model(kf.x, sc.velocity_sigma_m_s), "still_velocity", counts)
        if rec is None:
            return
        counts.used += rec.accepted
        counts.gated += not rec.accepted
        if rec.accepted and sc.gyro_bias_update and np.all(np.isfinite(gyro_mean_rad_s)):
            fuse_or_refuse(kf, zero_rate_model(kf.x, gyro_mean_rad_s, self.sigma_rate), "still_rate", StreamCounts())


@dataclass(frozen=True)
class StillPlan:
    """What the stillness updates of a run are: on or not and why, the floor, and per IMU sample
    the detector's verdict and window mean gyro; ``rows`` the samples updated at."""

    enabled: bool
    why: str
    floor: StillFloor | None
    mask: np.ndarray
    gyro_mean: np.ndarray
    rows: np.ndarray

    def record(self, cfg: Config) -> dict:
        """For summary.json: the choice, the floor and thresholds, the still time detected."""
        out: dict = {"enabled": self.enabled, "why": self.why}
        if self.floor is not None:
            a, g = self.floor.thresholds(cfg.still)
            out.update(floor_from=self.floor.source, acc_threshold_m_s2=a, gyro_threshold_rad_s=g,
                       updates=int(len(self.rows)), still_s=float(len(self.rows) * cfg.still.period_s))
        return out


def plan_stillness(imu: ImuStream, cfg: Config, window: tuple[float, float, bool], gyro_bias_rad_s: np.ndarray,
                   t_from_s: float, has_vo: bool, has_range: bool) -> StillPlan:
    """The run's stillness updates (:func:`stillness_enabled`, :func:`still_floor`, :func:`still_mask`),
    from ``window`` = (start, end, in motion) of the alignment and the filter's start ``t_from_s``; the
    first update is on the first window wholly after ``t_from_s``."""
    enabled, why = stillness_enabled(cfg, has_vo, has_range)
    empty = np.zeros(0, dtype=np.int64)
    if not enabled:
        return StillPlan(False, why, None, np.zeros(len(imu), bool), np.zeros((0, 3)), empty)
    floor = still_floor(imu, window[0], window[1], window[2], gyro_bias_rad_s, cfg)
    mask, gyro_mean = still_mask(imu, floor, cfg)
    # the first window wholly after the filter's start: the alignment has used the samples before
    rows = still_update_rows(imu.t_s, mask, t_from_s + cfg.still.window_s, cfg.still.period_s)
    return StillPlan(True, why, floor, mask, gyro_mean, rows)
