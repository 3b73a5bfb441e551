"""Shared builders for the io tests: a small synthetic dataset with every stream, seeded."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uavpose.config import ImuConfig
from uavpose.dataset import (Calibration, CameraModel, Dataset, ImageStream, ImuStream, MagStream,
                             RangeStream, Truth, VoStream)
from uavpose.geometry import quat_exp, quat_mul, rot_to_quat

REPO = Path(__file__).resolve().parents[2]
DATA = REPO.parent / "shared" / "data"


def random_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    return q * np.sign(q[:, :1])


def make_dataset(seed: int = 0, n_imu: int = 400, frames: bool = False, t0_ns: int = 1_600_000_000_123_456_789,
                 latency: bool = True) -> Dataset:
    """A dataset with IMU (200 Hz), mag, range (with NaN), VO (two segments), truth and images."""
    rng = np.random.default_rng(seed)
    t_imu = np.arange(n_imu) * 0.005 + rng.uniform(0, 1e-5, n_imu)
    imu = ImuStream(t_imu, rng.normal(0, 0.3, (n_imu, 3)), rng.normal([0, 0, 9.81], 0.5, (n_imu, 3)))
    n_mag = n_imu // 4
    mag = MagStream(np.arange(n_mag) * 0.02 + 0.001, rng.normal([0, 20, -40], 1.0, (n_mag, 3)))
    n_rng = n_imu // 10
    r = rng.uniform(0.3, 5.0, n_rng)
    r[3] = np.nan
    rng_s = RangeStream(np.arange(n_rng) * 0.05 + 0.002, r)
    n_vo = n_imu // 8
    t_vo = np.arange(n_vo) * 0.04 + 0.003
    seg = (np.arange(n_vo) >= n_vo // 2).astype(int)
    vo = VoStream(t_vo, rng.normal(0, 2, (n_vo, 3)), random_quats(rng, n_vo), seg,
                  t_vo + 0.03 if latency else None)
    n_gt = n_imu // 2
    truth = Truth(np.arange(n_gt) * 0.01 + 0.0005, rng.normal(0, 3, (n_gt, 3)), random_quats(rng, n_gt),
                  rng.normal(0, 1, (n_gt, 3)), rng.normal(0, 0.01, (n_gt, 3)), rng.normal(0, 0.001, (n_gt, 3)))
    images = None
    if frames:
        imgs = [rng.integers(0, 256, (6, 8), dtype=np.uint8) for _ in range(5)]
        images = ImageStream(np.arange(5) * 0.05 + 0.004, frames=imgs)
    R_BC = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    T_BC = np.eye(4)
    T_BC[:3, :3] = R_BC
    T_BC[:3, 3] = [0.05, -0.01, 0.02]
    T_BR = np.diag([1.0, -1.0, -1.0, 1.0])
    T_BR[:3, 3] = [0.0, 0.03, -0.05]
    calib = Calibration(T_BC=T_BC, T_BR=T_BR,
                        camera=CameraModel(752, 480, 458.654, 457.296, 367.215, 248.375, "radtan",
                                           (-0.28, 0.07, 1.9e-4, 1.7e-05)),
                        imu_noise=ImuConfig(2e-3, 3e-3, 1.6968e-4, 1.9393e-5, 200.0),
                        range_min_m=0.2, range_max_m=6.0, mag_inclination_rad=1.1, mag_declination_rad=0.05)
    return Dataset(imu=imu, calib=calib, mag=mag, range=rng_s, vo=vo, images=images, truth=truth,
                   name=f"synthetic_{seed}", t0_ns=t0_ns, meta={"simulated": True})


def max_stream_diff(a: Dataset, b: Dataset, fields: dict[str, tuple[str, ...]] | None = None) -> dict[str, float]:
    """Largest absolute difference per stream field, comparing times on the absolute clock [s or unit]."""
    fields = fields or {"imu": ("gyro_rad_s", "acc_m_s2"), "mag": ("field_B",), "range": ("range_m",),
                        "vo": ("p_VC", "q_VC", "segment"), "truth": ("p_WB", "q_WB")}
    out = {}
    for stream, names in fields.items():
        sa, sb = getattr(a, stream), getattr(b, stream)
        if sa is None and sb is None:
            continue
        assert sa is not None and sb is not None, stream
        assert len(sa) == len(sb), (stream, len(sa), len(sb))
        ta = sa.t_s + (a.t0_ns - b.t0_ns) * 1e-9
        out[f"{stream}.t_s"] = float(np.abs(ta - sb.t_s).max()) if len(sa) else 0.0
        for n in names:
            va, vb = np.asarray(getattr(sa, n), float), np.asarray(getattr(sb, n), float)
            both_nan = np.isnan(va) & np.isnan(vb)
            out[f"{stream}.{n}"] = float(np.where(both_nan, 0.0, np.abs(va - vb)).max()) if va.size else 0.0
    return out
