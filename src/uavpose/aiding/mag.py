"""The magnetometer's heading as an aiding source after the alignment (beyond the paper; off by
default: the alignment uses it, the flight need not)."""

from __future__ import annotations

import numpy as np

from ..config import Config
from ..dataset import Calibration
from ..filter.eskf import Eskf
from ..models.mag import mag_yaw_model
from .counts import StreamCounts, fuse_or_refuse


class MagAiding:
    def __init__(self, cfg: Config, calib: Calibration, fuse_heading: bool) -> None:
        self.cfg = cfg
        self.calib = calib
        self.fuse_heading = fuse_heading

    def fuse(self, kf: Eskf, field_B: np.ndarray, counts: StreamCounts) -> None:
        """One magnetometer sample at the filter's time."""
        if not self.fuse_heading:
            counts.unused += 1
            return
        model = mag_yaw_model(kf.x, field_B, self.calib.mag_declination_rad, self.cfg.align.mag_heading_sigma_rad)
        rec = fuse_or_refuse(kf, model, "mag_heading", counts)
        if rec is None:
            return
        counts.used += rec.accepted
        counts.gated += not rec.accepted
