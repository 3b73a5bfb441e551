"""The camera-IMU time offset ``t_d`` as a filter state (docs/design.md 3.9): a one-value
augmented block ``t_d`` [s], constant, with the prior ``vision.time_offset_s`` and
``vision.time_offset_sigma_s`` (independent of the rest), added before the first VO pose is
fused and carried across VO segments; the visual pose's (r, H, R) advanced by it
(:func:`uavpose.models.time_offset.time_shifted`). ``time_offset_sigma_s`` 0: no state, every
pose advanced by the fixed ``time_offset_s``."""

from __future__ import annotations

import numpy as np

from ..config import VisionConfig
from ..filter.augmented import Constant
from ..filter.eskf import Eskf, Innovation
from ..filter.history import History
from ..models.time_offset import time_shifted, time_shifted_compiled

BLOCK = "t_d"


class TimeOffset:
    """The ``t_d`` block of the filter: added, applied to each visual pose, logged."""

    def __init__(self, cfg: VisionConfig, T_BC: np.ndarray) -> None:
        self.T_BC = T_BC
        self.estimated = cfg.time_offset_sigma_s > 0.0
        self.value_s = float(cfg.time_offset_s)  # the last estimate (the prior until a pose is fused) [s]
        self.sigma_s = float(cfg.time_offset_sigma_s)  # its one-sigma [s]
        self.log: History[tuple[float, float, float]] = History()  # (t, t_d, sigma) after each accepted visual pose

    def add(self, kf: Eskf) -> None:
        """The block, if it is estimated and not in the state: at the first VO pose fused, and
        again after a new VO segment dropped the augmented states (with the estimate and sigma
        then: only its correlations with the dropped states are lost)."""
        if self.estimated and BLOCK not in kf.aug_x:
            kf.add_block(BLOCK, "vec", [self.value_s], np.zeros((1, kf.P.shape[0])), [[self.sigma_s**2]], Constant())

    def shifted(self, kf: Eskf, meas: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``meas`` = (r, H, R) of a visual pose at the filter's time, the prediction advanced by
        the current ``t_d`` with the filter's velocity and its gyro sample there (compiled unless the
        filter runs its numpy reference update)."""
        col = kf.aug_slice(BLOCK).start if self.estimated else None
        t_d = float(kf.aug_x[BLOCK][0]) if self.estimated else self.value_s
        shift = time_shifted if kf.reference_update else time_shifted_compiled
        return shift(meas, kf.x, kf.gyro_rad_s, self.T_BC, t_d, kf.P.shape[0], col)

    def record(self, kf: Eskf, t_s: float, rec: Innovation | None) -> None:
        """After a visual pose update ``rec``, if it was accepted: the estimate and its sigma, logged."""
        if not self.estimated or rec is None or not rec.accepted:
            return
        i = kf.aug_slice(BLOCK).start
        self.value_s, self.sigma_s = float(kf.aug_x[BLOCK][0]), float(np.sqrt(kf.P[i, i]))
        self.log.append((t_s, self.value_s, self.sigma_s))
