"""The downward range sensor as an aiding source (docs/design.md 3.5 and 6): which readings are valid,
the consistency gate against spurious echoes, the range-height update, and the camera height
each accepted reading gives the scale pairs."""

from __future__ import annotations

import logging

import numpy as np

from ..config import Config
from ..dataset import Calibration
from ..filter.eskf import Eskf
from ..geometry import quat_to_rot
from ..models.range_height import range_height_model, tilt_cosine
from .counts import StreamCounts, fuse_or_refuse

log = logging.getLogger(__name__)


class RangeAiding:
    """Decides per reading: not valid (unused), inconsistent (gated), fused or not."""

    MAX_PREVIOUS_AGE_S = 0.2  # a reading is checked against a valid one at most this old [s]

    def __init__(self, cfg: Config, calib: Calibration, ground_z_m: float, fuse_height: bool) -> None:
        self.cfg = cfg
        self.calib = calib
        self.ground_z_m = ground_z_m
        self.fuse_height = fuse_height
        self.last_valid: tuple[float, float] | None = None  # (t, range) of the last valid reading, used or not
        self.same_since: tuple[float, float] | None = None  # (t, range) since when the readings repeat exactly
        self.stuck_at: list[float] = []  # times a stuck sensor was detected (one per episode)

    def valid(self, kf: Eskf, range_m: float) -> bool:
        """Finite, inside the sensor's reach, the sensor tilted no more than ``scale.max_tilt_rad``."""
        T_BR = self.calib.T_BR
        return (
            T_BR is not None
            and np.isfinite(range_m)
            and self.calib.range_min_m <= range_m <= self.calib.range_max_m
            and tilt_cosine(quat_to_rot(kf.x.q_WB), T_BR) >= np.cos(self.cfg.scale.max_tilt_rad)
        )

    def stuck(self, t_s: float, range_m: float) -> bool:
        """The same value, to the last bit, for ``vision.range_stuck_s``: a sensor that stopped
        measuring (a noisy echo never repeats exactly for that long); its readings are not used
        until the value changes. 0 turns the check off."""
        limit = self.cfg.vision.range_stuck_s
        if self.same_since is None or range_m != self.same_since[1]:
            self.same_since = (t_s, range_m)
            return False
        if limit <= 0.0 or t_s - self.same_since[0] < limit:
            return False
        if not self.stuck_at or self.stuck_at[-1] < self.same_since[0]:
            self.stuck_at.append(t_s)
            log.warning("range sensor stuck at %.3f m since t = %.2f s (detected at t = %.2f s): not used until it changes",
                        range_m, self.same_since[0], t_s)
        return True

    def consistent(self, kf: Eskf, prev: tuple[float, float] | None, t_s: float, range_m: float, tol_m: float) -> bool:
        """The reading agrees with the previous valid one, no more than 0.2 s before it, within
        ``tol_m`` plus the vertical speed times the interval."""
        if prev is None or t_s - prev[0] > self.MAX_PREVIOUS_AGE_S:
            return False
        return abs(range_m - prev[1]) <= tol_m + abs(float(kf.x.v_WB[2])) * (t_s - prev[0])

    def fuse(self, kf: Eskf, t_s: float, range_m: float, counts: StreamCounts) -> float | None:
        """One reading at the filter's time; returns the camera height in W above the ground it
        gives [m], or None when it is not valid, not consistent or gated."""
        valid = self.valid(kf, range_m)
        prev, self.last_valid = self.last_valid, ((t_s, float(range_m)) if valid else None)
        if not valid:
            counts.unused += 1
            return None
        if self.stuck(t_s, float(range_m)):
            counts.unused += 1
            return None
        tol = self.cfg.vision.range_consistency_m
        if tol > 0.0 and not self.consistent(kf, prev, t_s, float(range_m), tol):
            counts.gated += 1
            return None
        T_BR = self.calib.T_BR
        accepted = True
        if self.fuse_height:
            model = range_height_model(kf.x, range_m, T_BR, self.ground_z_m, self.cfg.vision.range_sigma_m)
            rec = fuse_or_refuse(kf, model, "range_height", counts)
            if rec is None:
                return None
            accepted = rec.accepted
        counts.used += accepted
        counts.gated += not accepted
        if not accepted:  # a gated reading (spurious echo) gives no scale height either
            return None
        R_WB = quat_to_rot(kf.x.q_WB)
        return range_m * tilt_cosine(R_WB, T_BR) + float((R_WB @ (self.calib.T_BC[:3, 3] - T_BR[:3, 3]))[2])
