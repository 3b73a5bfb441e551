"""ASL/EuRoC ``sensor.yaml`` files: extrinsics ``T_BS``, camera model, IMU noise, range limits.

EuRoC's keys (``T_BS: {rows, cols, data}`` row-major, ``intrinsics: [fu, fv, cu, cv]``,
``distortion_model: radial-tangential | equidistant``, ``distortion_coefficients``, ``resolution``,
the four Kalibr noise densities) are read as EuRoC writes them; a first line ``%YAML:1.0``
(OpenCV's) is ignored. This project's additions: ``range0`` (``min_range``, ``max_range``),
``mag0`` (``inclination_rad``, ``declination_rad``) and ``simulated: true`` on simulated streams.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..config import ImuConfig
from ..dataset import CameraModel
from ..errors import InputError

_DISTORTION_NAMES = {"radial-tangential": "radtan", "radtan": "radtan", "plumb_bob": "radtan",
                     "equidistant": "equidistant", "fisheye": "equidistant"}
_N_COEFFS = {"radtan": (4, 5), "equidistant": (4,)}
SAFE_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's when built with it: ~10x faster


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Parse a YAML mapping; errors name the file."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from e
    if text.startswith("%YAML:"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        data = yaml.load(text, Loader=SAFE_LOADER)
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from e
    if not isinstance(data, dict):
        raise InputError(f"{path}: expected a YAML mapping")
    return data


def matrix4(value: Any, source: str) -> np.ndarray:
    """A 4x4 matrix from ``{rows, cols, data: [16]}`` or a nested 4x4 list; validated."""
    data = value.get("data") if isinstance(value, dict) else value
    try:
        m = np.array(data, dtype=float).reshape(4, 4)
    except (TypeError, ValueError) as e:
        raise InputError(f"{source}: expected 16 numbers (a 4x4 matrix)") from e
    r = m[:3, :3]
    if not np.isfinite(m).all() or np.abs(r.T @ r - np.eye(3)).max() > 1e-4 or np.linalg.det(r) < 0:
        raise InputError(f"{source}: not a rigid transform (rotation block not orthonormal)")
    return m


def number(d: dict, key: str, source: str, default: float | None = None) -> float:
    """Required (or defaulted) finite float field ``key`` of mapping ``d``."""
    if key not in d or d[key] is None:
        if default is None:
            raise InputError(f"{source}: missing field {key!r}")
        return default
    try:
        v = float(d[key])
    except (TypeError, ValueError) as e:
        raise InputError(f"{source}: field {key!r} is not a number ({d[key]!r})") from e
    if not np.isfinite(v):
        raise InputError(f"{source}: field {key!r} is not finite")
    return v


def imu_noise(d: dict, source: str, rate_key: str = "rate_hz") -> ImuConfig:
    """The four Kalibr noise densities and the rate (docs/design.md 3.1)."""
    keys = ("accelerometer_noise_density", "accelerometer_random_walk", "gyroscope_noise_density",
            "gyroscope_random_walk")
    vals = [number(d, k, source) for k in keys]
    for k, v in zip(keys, vals):
        if v <= 0:
            raise InputError(f"{source}: field {k!r} must be positive, got {v}")
    rate_hz = number(d, rate_key, source, 200.0)
    if rate_hz <= 0:
        raise InputError(f"{source}: field {rate_key!r} must be positive, got {rate_hz}")
    return ImuConfig(*vals, rate_hz=rate_hz)


def camera_model(intrinsics: Any, resolution: Any, model: str, coeffs: Any, source: str,
                 projection: str = "pinhole") -> CameraModel:
    """A :class:`CameraModel` from EuRoC/Kalibr fields; pinhole projection only."""
    if str(projection).lower() != "pinhole":
        raise InputError(f"{source}: camera_model {projection!r} is not supported (pinhole only)")
    dist = _DISTORTION_NAMES.get(str(model).lower())
    if dist is None:
        raise InputError(f"{source}: distortion_model {model!r} is not radial-tangential or equidistant")
    try:
        fx, fy, cx, cy = (float(v) for v in intrinsics)
        w, h = (int(v) for v in resolution)
        k = tuple(float(v) for v in (coeffs or []))
    except (TypeError, ValueError) as e:
        raise InputError(f"{source}: intrinsics must be 4 numbers and resolution 2 integers") from e
    if len(k) not in _N_COEFFS[dist]:
        raise InputError(f"{source}: {dist} needs {' or '.join(map(str, _N_COEFFS[dist]))} coefficients, got {len(k)}")
    if min(fx, fy, w, h) <= 0 or not np.isfinite([fx, fy, cx, cy, *k]).all():
        raise InputError(f"{source}: non-positive or non-finite camera intrinsics")
    return CameraModel(w, h, fx, fy, cx, cy, dist, k)


def read_camera_yaml(path: str | Path) -> tuple[CameraModel, np.ndarray]:
    """EuRoC ``cam0/sensor.yaml`` -> (camera model, ``T_BS`` = pose of the camera in the body)."""
    d = load_yaml(path)
    src = str(path)
    for key in ("T_BS", "intrinsics", "resolution"):
        if key not in d:
            raise InputError(f"{src}: missing field {key!r}")
    cam = camera_model(d["intrinsics"], d["resolution"], d.get("distortion_model", "radial-tangential"),
                       d.get("distortion_coefficients", [0.0] * 4), src, d.get("camera_model", "pinhole"))
    return cam, matrix4(d["T_BS"], f"{src}: T_BS")


# ------------------------------------------------------------------------------------- writing


def yfloat(x: float) -> str:
    """A float YAML 1.1 reads back as the same float (PyYAML wants a dot: ``1.0e-05``)."""
    x = float(x)
    if not np.isfinite(x):
        return ".nan" if np.isnan(x) else (".inf" if x > 0 else "-.inf")
    r = repr(x)
    if "e" in r and "." not in r.split("e")[0]:
        r = r.replace("e", ".0e")
    return r


def yaml_matrix(m: np.ndarray) -> str:
    vals = [yfloat(v) for v in np.asarray(m, dtype=float).reshape(-1)]
    rows = [", ".join(vals[i:i + 4]) for i in range(0, 16, 4)]
    return "  cols: 4\n  rows: 4\n  data: [" + ",\n         ".join(rows) + "]\n"


def sensor_yaml(sensor_type: str, comment: str, T_BS: np.ndarray, fields: dict[str, str],
                simulated: bool) -> str:
    """Text of a sensor.yaml; ``fields`` values are already YAML text."""
    out = [f"sensor_type: {sensor_type}", f"comment: {comment}"]
    if simulated:
        out.append("simulated: true")
    out.append("")
    out.append("# Sensor extrinsics wrt. the body-frame.")
    out.append("T_BS:\n" + yaml_matrix(T_BS).rstrip("\n"))
    out += [f"{k}: {v}" for k, v in fields.items()]
    return "\n".join(out) + "\n"


def camera_fields(cam: CameraModel) -> dict[str, str]:
    model = "radial-tangential" if cam.distortion_model == "radtan" else cam.distortion_model
    return {
        "resolution": f"[{cam.width}, {cam.height}]",
        "camera_model": "pinhole",
        "intrinsics": f"[{yfloat(cam.fx)}, {yfloat(cam.fy)}, {yfloat(cam.cx)}, {yfloat(cam.cy)}] #fu, fv, cu, cv",
        "distortion_model": model,
        "distortion_coefficients": "[" + ", ".join(yfloat(k) for k in cam.distortion) + "]",
    }


def imu_fields(noise: ImuConfig) -> dict[str, str]:
    return {
        "rate_hz": yfloat(noise.rate_hz),
        "gyroscope_noise_density": yfloat(noise.gyroscope_noise_density) + "  # [ rad / s / sqrt(Hz) ]",
        "gyroscope_random_walk": yfloat(noise.gyroscope_random_walk) + "  # [ rad / s^2 / sqrt(Hz) ]",
        "accelerometer_noise_density": yfloat(noise.accelerometer_noise_density) + "  # [ m / s^2 / sqrt(Hz) ]",
        "accelerometer_random_walk": yfloat(noise.accelerometer_random_walk) + "  # [ m / s^3 / sqrt(Hz) ]",
    }
