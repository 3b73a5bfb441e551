"""The streaming estimator after alignment (docs/design.md section 8): push measurements in time
order, read the state. A thin facade over the filter and the aiding sources: it propagates,
refuses late measurements, hands each one to its source (:mod:`uavpose.aiding`) and counts;
:mod:`uavpose.pipeline` runs a whole dataset through it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .aiding.counts import StreamCounts
from .aiding.mag import MagAiding
from .aiding.range import RangeAiding
from .aiding.scale import ScaleEstimator
from .aiding.still import StillAiding, StillPlan
from .aiding.vision import VisionAiding, valid_vo_pose
from .aiding.vo_frame import VoAnchor
from .align import AlignmentResult
from .config import Config
from .dataset import Calibration
from .filter.history import History

STREAMS = ("imu", "range", "vo", "mag", "zupt")


@dataclass
class Estimator:
    """Streaming estimator after alignment (docs/design.md section 8). Push measurements in time order."""

    cfg: Config
    calib: Calibration
    alignment: AlignmentResult
    ground_z_m: float = 0.0
    use_range_height: bool = True
    use_mag_heading: bool = False
    fixed_vo_frame: tuple[float, np.ndarray] | None = None  # (lambda, T_WV) known by calibration
    counts: dict[str, StreamCounts] = field(default_factory=dict)
    still_plan: StillPlan | None = None  # the run's stillness updates and their floor (aiding/still.py); None: none

    def __post_init__(self) -> None:
        self.kf = self.alignment.filter
        self.range = RangeAiding(self.cfg, self.calib, self.ground_z_m, self.use_range_height)
        self.vision = VisionAiding(self.cfg, self.calib, self.fixed_vo_frame)
        self.mag = MagAiding(self.cfg, self.calib, self.use_mag_heading)
        self.still = StillAiding(self.cfg, None if self.still_plan is None else self.still_plan.floor)
        for s in STREAMS:
            self.counts[s] = StreamCounts()

    def _late(self, stream: str, t_s: float) -> bool:
        """A measurement stamped before the filter's time: counted as late and not fused."""
        if t_s < self.kf.t_s - 1e-12:
            self.counts[stream].late += 1
            return True
        return False

    def push_imu_batch(self, t_s: np.ndarray, gyro: np.ndarray, acc: np.ndarray) -> dict[str, np.ndarray]:
        """Propagate through IMU samples (validated stream); returns per-sample outputs."""
        n = len(t_s)
        self.counts["imu"].read += n
        if self.vision.anchor_states:
            self.vision.errors.update_noise_frames(self.kf)
        out = self.kf.predict_batch(t_s, gyro, acc)
        self.counts["imu"].used += n
        return out

    def push_range(self, t_s: float, range_m: float) -> None:
        """A range reading at the filter's current time (the caller propagated to ``t_s``)."""
        self.counts["range"].read += 1
        if self._late("range", t_s):
            return
        h_C = self.range.fuse(self.kf, t_s, range_m, self.counts["range"])
        self.vision.on_range(self.kf, t_s, h_C)

    def push_vo(self, t_s: float, p_VC: np.ndarray, q_VC: np.ndarray, segment: int = 0) -> None:
        """A VO camera pose in V at the filter's current time."""
        c = self.counts["vo"]
        c.read += 1
        if not valid_vo_pose(p_VC, q_VC):
            c.dropped += 1
            return
        if self._late("vo", t_s):
            return
        self.vision.fuse(self.kf, t_s, p_VC, q_VC, segment, c)

    def push_mag(self, t_s: float, field_B: np.ndarray) -> None:
        """A magnetometer sample at the filter's current time."""
        self.counts["mag"].read += 1
        if self._late("mag", t_s):
            return
        self.mag.fuse(self.kf, field_B, self.counts["mag"])

    def push_zupt(self, t_s: float, gyro_mean_rad_s: np.ndarray) -> None:
        """The IMU still over the detector's window ending now (:mod:`uavpose.aiding.still`):
        zero velocity and, with ``still.gyro_bias_update``, zero rate with this mean gyro reading."""
        self.counts["zupt"].read += 1
        if self._late("zupt", t_s):
            return
        self.still.fuse(self.kf, gyro_mean_rad_s, self.counts["zupt"])

    # ------------------------------------------------------------ what the VO source holds

    @property
    def scale(self) -> ScaleEstimator:
        """The current VO segment's scale pairs and WLS (docs/design.md section 6)."""
        return self.vision.scale

    @property
    def anchor(self) -> VoAnchor | None:
        return self.vision.anchor

    @property
    def fusion_anchor(self) -> VoAnchor | None:
        """The anchor as fusion began (before any map reset moved it)."""
        return self.vision.fusion_anchor

    @property
    def scale_value(self) -> float | None:
        return self.vision.scale_value

    @property
    def scale_sigma(self) -> float:
        return self.vision.scale_sigma

    @property
    def scale_accepted_wide(self) -> bool:
        return self.vision.scale_accepted_wide

    @property
    def scale_log(self) -> History[tuple[float, float, float]]:
        return self.vision.scale_log

    @property
    def fusing_since_s(self) -> float | None:
        return self.vision.fusing_since_s

    @property
    def range_stuck_at(self) -> list[float]:
        """Times a stuck range sensor was detected (``vision.range_stuck_s``), one per episode."""
        return self.range.stuck_at

    @property
    def vo_resets(self) -> list[float]:
        """Times T_WV was anchored again after the VO had been rejected for ``vision.vo_reset_after_s``."""
        return self.vision.resets

    @property
    def time_offset_log(self) -> History[tuple[float, float, float]]:
        """``(t, t_d, sigma)`` [s] after each accepted VO pose (docs/design.md 3.9)."""
        return self.vision.time_offset.log

    def vo_alone_frame(self) -> tuple[float, np.ndarray] | None:
        """``(lambda, T_WV)`` for VO alone (:meth:`uavpose.aiding.vision.VisionAiding.vo_alone_frame`)."""
        return self.vision.vo_alone_frame()

    def R_WV_estimate(self) -> np.ndarray | None:
        """``R_WV`` as the scale pairs use it."""
        return self.vision.R_WV_estimate(self.kf)
