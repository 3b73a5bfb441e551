"""Kalibr calibration files: camchain yaml and IMU yaml -> camera model, ``T_BC``, IMU noise.

Camchain (``kalibr_calibrate_imu_camera`` output): ``cam0: {T_cam_imu (4x4, maps IMU points into
the camera, so T_BC = inv(T_cam_imu)), camera_model: pinhole, intrinsics: [fu, fv, pu, pv],
distortion_model: radtan | equidistant, distortion_coeffs, resolution: [w, h],
timeshift_cam_imu (t_imu = t_cam + shift) [s]}``. IMU yaml: Kalibr's input ``imu.yaml`` (flat keys)
or its ``imu0:`` result block, with ``accelerometer_noise_density`` ... ``update_rate``. Both are
usable in place of the ASL ``sensor.yaml`` files (docs/design.md section 3.1 for the noise units).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ImuConfig
from ..dataset import Calibration, CameraModel
from ..errors import InputError
from ..geometry import pose_inv
from .asl_yaml import camera_model, imu_noise, load_yaml, matrix4, number, yfloat
from .atomic import atomic_write_text


@dataclass(frozen=True)
class KalibrCamera:
    """One camera of a camchain: model, pose in the IMU frame, and the camera-IMU time shift."""

    camera: CameraModel
    T_BC: np.ndarray
    timeshift_cam_imu_s: float = 0.0


def read_kalibr_camchain(path: str | Path, cam: str = "cam0") -> KalibrCamera:
    """Camera ``cam`` of a Kalibr camchain yaml (``T_BC = inv(T_cam_imu)``)."""
    d = load_yaml(path)
    if cam not in d or not isinstance(d[cam], dict):
        raise InputError(f"{path}: no camera {cam!r} (have {', '.join(map(str, d)) or 'nothing'})")
    c = d[cam]
    src = f"{path}: {cam}"
    for key in ("T_cam_imu", "intrinsics", "resolution"):
        if key not in c:
            raise InputError(f"{src}: missing field {key!r}")
    model = camera_model(c["intrinsics"], c["resolution"], c.get("distortion_model", "radtan"),
                         c.get("distortion_coeffs", [0.0] * 4), src, c.get("camera_model", "pinhole"))
    T_cam_imu = matrix4(c["T_cam_imu"], f"{src}: T_cam_imu")
    return KalibrCamera(model, pose_inv(T_cam_imu), number(c, "timeshift_cam_imu", src, 0.0))


def read_kalibr_imu(path: str | Path, imu: str = "imu0") -> ImuConfig:
    """IMU noise from a Kalibr IMU yaml (flat keys or an ``imu0:`` block); rate from ``update_rate``."""
    d = load_yaml(path)
    block = d[imu] if isinstance(d.get(imu), dict) else d
    return imu_noise(block, f"{path}", rate_key="update_rate")


def read_kalibr(camchain: str | Path | None = None, imu: str | Path | None = None,
                base: Calibration | None = None, cam: str = "cam0") -> Calibration:
    """``base`` (default: a fresh :class:`Calibration`) with the camera and/or IMU noise replaced."""
    base = base or Calibration()
    kw = {f: getattr(base, f) for f in base.__dataclass_fields__}
    if camchain is not None:
        kc = read_kalibr_camchain(camchain, cam)
        kw.update(camera=kc.camera, T_BC=kc.T_BC)
    if imu is not None:
        kw["imu_noise"] = read_kalibr_imu(imu)
    return Calibration(**kw)


def _list(vals) -> str:
    return "[" + ", ".join(yfloat(v) for v in vals) + "]"


def write_kalibr_camchain(camera: CameraModel, T_BC: np.ndarray, path: str | Path,
                          timeshift_cam_imu_s: float = 0.0, rostopic: str = "/cam0/image_raw") -> None:
    """A Kalibr camchain yaml with one camera ``cam0`` (atomic)."""
    T_cam_imu = pose_inv(np.asarray(T_BC, dtype=float))
    rows = [_list(r) for r in T_cam_imu]
    text = "\n".join([
        "cam0:",
        "  T_cam_imu:",
        *[f"  - {r}" for r in rows],
        "  cam_overlaps: []",
        "  camera_model: pinhole",
        f"  distortion_coeffs: {_list(camera.distortion)}",
        f"  distortion_model: {camera.distortion_model}",
        f"  intrinsics: {_list([camera.fx, camera.fy, camera.cx, camera.cy])}",
        f"  resolution: [{camera.width}, {camera.height}]",
        f"  rostopic: {rostopic}",
        f"  timeshift_cam_imu: {yfloat(timeshift_cam_imu_s)}",
    ])
    atomic_write_text(path, text + "\n")


def write_kalibr_imu(noise: ImuConfig, path: str | Path, rostopic: str = "/imu0") -> None:
    """A Kalibr input ``imu.yaml`` (flat keys, atomic)."""
    text = "\n".join([
        f"accelerometer_noise_density: {yfloat(noise.accelerometer_noise_density)}  # [m/s^2/sqrt(Hz)]",
        f"accelerometer_random_walk: {yfloat(noise.accelerometer_random_walk)}  # [m/s^3/sqrt(Hz)]",
        f"gyroscope_noise_density: {yfloat(noise.gyroscope_noise_density)}  # [rad/s/sqrt(Hz)]",
        f"gyroscope_random_walk: {yfloat(noise.gyroscope_random_walk)}  # [rad/s^2/sqrt(Hz)]",
        f"rostopic: {rostopic}",
        f"update_rate: {yfloat(noise.rate_hz)}  # [Hz]",
    ])
    atomic_write_text(path, text + "\n")


__all__ = ["KalibrCamera", "read_kalibr_camchain", "read_kalibr_imu", "read_kalibr",
           "write_kalibr_camchain", "write_kalibr_imu"]
