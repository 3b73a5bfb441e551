"""Checks of a recording's streams that explain a run's warnings: a VO too short or off the IMU's
clock, an IMU axis clipped at its limit. They read the dataset only; what they find is said in
``summary.json``'s ``warnings`` and on stderr (:func:`uavpose.app.summary.fusion_warnings`)."""

from __future__ import annotations

import numpy as np

from ..dataset import Dataset

CLIP_RUN = 3  # an axis held at its extreme value for this many consecutive samples is clipped


def vo_outside_imu(ds: Dataset) -> int:
    """How many VO poses lie outside the IMU's time span (the filter cannot fuse them)."""
    if ds.vo is None:
        return 0
    t = ds.vo.t_s
    return int(((t < ds.imu.t_s[0]) | (t > ds.imu.t_s[-1])).sum())


def vo_coverage_problem(ds: Dataset) -> str | None:
    """Why the VO stream cannot give a scale whatever the filter does, or None."""
    vo, imu = ds.vo, ds.imu
    if vo is None or not len(vo):
        return None
    if len(vo) < 2:
        return "it has a single pose, and the scale needs height changes between poses"
    if vo_outside_imu(ds) == len(vo):
        return (f"its stamps [{vo.t_s[0]:.2f}, {vo.t_s[-1]:.2f}] s lie outside the IMU's [{imu.t_s[0]:.2f}, "
                f"{imu.t_s[-1]:.2f}] s (another clock or another recording?)")
    return None


def held_runs(x: np.ndarray, value: float) -> tuple[int, int]:
    """(samples, longest run) of ``x`` exactly equal to ``value``."""
    at = np.concatenate([[False], x == value, [False]])
    edges = np.flatnonzero(np.diff(at.astype(np.int8)))
    lengths = edges[1::2] - edges[::2]
    return int(at.sum()), int(lengths.max()) if len(lengths) else 0


def clipped_axes(ds: Dataset) -> list[str]:
    """Each IMU axis whose extreme value is held for :data:`CLIP_RUN` or more consecutive samples
    while the axis moves (a flat top at the sensor's limit: the true value was beyond it)."""
    out = []
    for sensor, data, unit in (("gyro", ds.imu.gyro_rad_s, "rad/s"), ("accelerometer", ds.imu.acc_m_s2, "m/s^2")):
        for axis, name in enumerate("xyz"):
            x = data[:, axis]
            if len(x) < CLIP_RUN or np.ptp(x) == 0.0:
                continue
            for extreme in (x.min(), x.max()):
                n, run = held_runs(x, extreme)
                if run >= CLIP_RUN:
                    out.append(f"imu: the {sensor}'s {name} axis is held at {extreme:.4g} {unit} in {n} samples "
                               f"(up to {run} in a row): clipped at the sensor's limit? the INS is wrong there")
    return out


__all__ = ["CLIP_RUN", "clipped_axes", "held_runs", "vo_coverage_problem", "vo_outside_imu"]
