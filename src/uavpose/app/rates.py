"""The IMU's nominal rate for a run: what the config says, else what the stamps say.

The rate counts the alignment window's samples, sizes the stillness updates and sets the gap
threshold (``imu.max_gap_periods`` periods). A declared rate (the recording's ``sensor.yaml``, or
the filter's default) within :data:`AGREE` of the stamps' median interval is kept as it is; one
further off is replaced by the measured rate, and said. A rate the ``--config`` file sets is
the user's and stays, with a warning when the stamps disagree."""

from __future__ import annotations

import dataclasses

import numpy as np

from ..config import Config
from ..dataset import Dataset

AGREE = 0.01  # relative difference within which a declared rate is the stamps' rate
FAR = 0.10  # relative difference beyond which a rate the config sets is warned about


def measured_rate_hz(t_s: np.ndarray) -> float:
    """1 / the median sampling interval (NaN with fewer than two samples)."""
    dt = np.diff(t_s)
    return float(1.0 / np.median(dt)) if len(dt) else float("nan")


def resolve_imu_rate(cfg: Config, ds: Dataset, config_sets_rate: bool, declared_by: str) -> tuple[Config, dict]:
    """``cfg`` with the IMU rate in use, and the record of it for ``summary.json``:
    ``{"rate_hz", "source", "measured_hz", "warning"}`` (``warning`` None when all agree)."""
    measured = measured_rate_hz(ds.imu.t_s)
    declared = cfg.imu.rate_hz
    info = {"rate_hz": declared, "source": declared_by, "measured_hz": measured, "warning": None}
    if not np.isfinite(measured):
        return cfg, info
    off = abs(declared / measured - 1.0)
    if config_sets_rate:
        if off > FAR:
            info["warning"] = (f"imu: the config's rate_hz {declared:g} Hz is far from the stamps' {measured:.4g} Hz "
                               "(median interval): gaps and the alignment window are counted at the config's rate")
        return cfg, info
    if off <= AGREE:
        return cfg, info
    info.update(rate_hz=measured, source=f"measured from the stamps (median interval; {declared_by} said {declared:g} Hz)")
    if declared_by != "filter default":
        info["warning"] = (f"imu: {declared_by} says {declared:g} Hz but the stamps give {measured:.4g} Hz "
                           "(median interval): using the stamps' rate")
    return dataclasses.replace(cfg, imu=dataclasses.replace(cfg.imu, rate_hz=measured)), info


__all__ = ["AGREE", "FAR", "measured_rate_hz", "resolve_imu_rate"]
