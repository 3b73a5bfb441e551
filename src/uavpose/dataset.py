"""The one in-memory dataset type that every reader and the simulator return (docs/design.md section 9).

Times are float64 seconds since the dataset's first stamp (``t0_ns`` keeps that epoch, int64 ns).
Quaternions are Hamilton ``[w, x, y, z]``. Arrays are validated for shape and finiteness where a
NaN has no meaning (a range of NaN means "no valid echo" and is allowed).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .config import ImuConfig
from .errors import InputError


def _check(name: str, a: np.ndarray, shape_tail: tuple[int, ...], n: int | None, allow_nan: bool = False) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    if a.shape[1:] != shape_tail or (n is not None and a.shape[0] != n):
        want = ("N",) + shape_tail if n is None else (n,) + shape_tail
        raise InputError(f"{name}: expected shape {want}, got {a.shape}")
    bad = ~np.isfinite(a) if not allow_nan else np.isinf(a)
    if bad.any():
        row = int(np.argwhere(bad)[0][0])
        raise InputError(f"{name}: non-finite value at row {row}")
    return a


def _check_times(name: str, t: np.ndarray) -> np.ndarray:
    t = _check(name + ".t_s", t, (), None)
    d = np.diff(t)
    if (d <= 0).any():
        row = int(np.argmax(d <= 0)) + 1
        raise InputError(f"{name}.t_s: time not increasing at row {row} ({t[row - 1]!r} -> {t[row]!r})")
    return t


@dataclass(frozen=True)
class ImuStream:
    """IMU samples: angular rate [rad/s] and specific force [m/s^2] in B."""

    t_s: np.ndarray
    gyro_rad_s: np.ndarray
    acc_m_s2: np.ndarray

    def __post_init__(self) -> None:
        t = _check_times("imu", self.t_s)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "gyro_rad_s", _check("imu.gyro_rad_s", self.gyro_rad_s, (3,), len(t)))
        object.__setattr__(self, "acc_m_s2", _check("imu.acc_m_s2", self.acc_m_s2, (3,), len(t)))

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class MagStream:
    """Magnetometer samples in B. Only the direction is used; ``unit`` is informative (e.g. 'uT')."""

    t_s: np.ndarray
    field_B: np.ndarray
    unit: str = "uT"

    def __post_init__(self) -> None:
        t = _check_times("mag", self.t_s)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "field_B", _check("mag.field_B", self.field_B, (3,), len(t)))

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class RangeStream:
    """Downward range sensor: distance along the sensor's +z [m]; NaN means no valid echo."""

    t_s: np.ndarray
    range_m: np.ndarray

    def __post_init__(self) -> None:
        t = _check_times("range", self.t_s)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "range_m", _check("range.range_m", self.range_m, (), len(t), allow_nan=True))

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class VoStream:
    """Visual odometry: camera pose in V (VO units, unknown scale) at each image time.

    ``segment`` numbers the VO maps: a new map (after tracking was lost) has its own frame and scale.
    ``t_arrival_s`` is when the pose became available (image time + latency); offline processing
    uses ``t_s`` (the image time), the streaming API the arrival time.
    """

    t_s: np.ndarray
    p_VC: np.ndarray
    q_VC: np.ndarray
    segment: np.ndarray | None = None
    t_arrival_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = _check_times("vo", self.t_s)
        n = len(t)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "p_VC", _check("vo.p_VC", self.p_VC, (3,), n))
        q = _check("vo.q_VC", self.q_VC, (4,), n)
        norms = np.linalg.norm(q, axis=1)
        if n and np.abs(norms - 1.0).max() > 1e-3:
            row = int(np.argmax(np.abs(norms - 1.0)))
            raise InputError(f"vo.q_VC: quaternion at row {row} is not unit (norm {norms[row]:.6f})")
        object.__setattr__(self, "q_VC", q / norms[:, None] if n else q)
        seg = np.zeros(n, dtype=int) if self.segment is None else np.asarray(self.segment, dtype=int)
        if seg.shape != (n,):
            raise InputError(f"vo.segment: expected shape ({n},), got {seg.shape}")
        object.__setattr__(self, "segment", seg)
        if self.t_arrival_s is not None:
            object.__setattr__(self, "t_arrival_s", _check("vo.t_arrival_s", self.t_arrival_s, (), n))

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class ImageStream:
    """Camera frames: either file paths or in-memory grey images (uint8, H x W)."""

    t_s: np.ndarray
    paths: tuple[str, ...] | None = None
    frames: list[np.ndarray] | None = None

    def __post_init__(self) -> None:
        t = _check_times("images", self.t_s)
        object.__setattr__(self, "t_s", t)
        count = len(self.paths) if self.paths is not None else len(self.frames or [])
        if count != len(t):
            raise InputError(f"images: {len(t)} stamps but {count} frames")

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class Truth:
    """Ground truth of the body (IMU) pose in W; velocity and biases when known."""

    t_s: np.ndarray
    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray | None = None
    b_a: np.ndarray | None = None
    b_g: np.ndarray | None = None

    def __post_init__(self) -> None:
        t = _check_times("truth", self.t_s)
        n = len(t)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "p_WB", _check("truth.p_WB", self.p_WB, (3,), n))
        q = _check("truth.q_WB", self.q_WB, (4,), n)
        object.__setattr__(self, "q_WB", q / np.linalg.norm(q, axis=1)[:, None])
        for name in ("v_WB", "b_a", "b_g"):
            val = getattr(self, name)
            if val is not None:
                object.__setattr__(self, name, _check(f"truth.{name}", val, (3,), n))

    def __len__(self) -> int:
        return len(self.t_s)


@dataclass(frozen=True)
class CameraModel:
    """Pinhole camera with radial-tangential (``radtan``: k1 k2 p1 p2) or ``equidistant`` (k1..k4)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "radtan"
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])


def check_range_limits(lo: float, hi: float, where: str) -> None:
    """Refuse range-sensor limits no reading could pass (``where`` names the file or field)."""
    if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo < hi):
        raise InputError(f"{where}: min_range {lo!r} m and max_range {hi!r} m must be finite with "
                         "0 <= min_range < max_range")


@dataclass(frozen=True)
class Calibration:
    """Sensor extrinsics and intrinsics. ``T_BC``: camera in body; ``T_BR``: range sensor in body."""

    T_BC: np.ndarray = field(default_factory=lambda: np.eye(4))
    T_BR: np.ndarray | None = None
    camera: CameraModel | None = None
    imu_noise: ImuConfig | None = None  # the recording's IMU noise (Kalibr names), as the filter's config
    range_min_m: float = 0.2
    range_max_m: float = 6.0
    mag_inclination_rad: float | None = None
    mag_declination_rad: float = 0.0

    def __post_init__(self) -> None:
        check_range_limits(self.range_min_m, self.range_max_m, "calibration")
        for name in ("T_BC", "T_BR"):
            t = getattr(self, name)
            if t is None:
                continue
            t = np.asarray(t, dtype=float)
            if t.shape != (4, 4) or not np.isfinite(t).all():
                raise InputError(f"calibration.{name}: expected a finite 4x4 matrix, got shape {t.shape}")
            r = t[:3, :3]
            if np.abs(r.T @ r - np.eye(3)).max() > 1e-4 or np.linalg.det(r) < 0:
                raise InputError(f"calibration.{name}: rotation block is not a proper rotation")
            object.__setattr__(self, name, t)


@dataclass(frozen=True)
class Dataset:
    """Everything the pipeline consumes. The pipeline never reads files; readers build this."""

    imu: ImuStream
    calib: Calibration
    mag: MagStream | None = None
    range: RangeStream | None = None
    vo: VoStream | None = None
    images: ImageStream | None = None
    truth: Truth | None = None
    name: str = "dataset"
    t0_ns: int = 0
    meta: dict[str, Any] = field(default_factory=dict)
