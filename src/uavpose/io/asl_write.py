"""Write a :class:`Dataset` as an ASL ``mav0`` folder (the layout :func:`uavpose.io.asl.read_asl` reads).

Stamps are int64 ns (``t0_ns + round(t_s 1e9)``), values Python's shortest exact repr, so a
round trip reproduces the dataset. The IMU is written in its own frame with ``T_BS = I`` (B is
the IMU frame). Streams named by ``dataset.meta["simulated"]`` (True = all) get ``simulated: true``
in their ``sensor.yaml``. Called on a fresh temporary folder by ``write_asl``, which renames it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..config import ImuConfig
from ..dataset import Dataset
from .asl_yaml import camera_fields, imu_fields, sensor_yaml, yfloat
from .assemble import dataset_to_ns, simulated_streams
from .png import encode_png_gray
from .trajectory import Trajectory, write_euroc_gt

IMU_HEADER = ("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
              "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]")
MAG_HEADER = "#timestamp [ns],m_x [uT],m_y [uT],m_z [uT]"
RANGE_HEADER = "#timestamp [ns],range [m]"
VO_HEADER = "#timestamp [ns],p_x,p_y,p_z,q_w,q_x,q_y,q_z,segment"


def _csv(path: Path, header: str, t_ns: np.ndarray, cols: list[np.ndarray]) -> None:
    vals = np.column_stack([np.asarray(c, dtype=float).reshape(len(t_ns), -1) for c in cols])
    lines = [header] + [f"{t}," + ",".join(map(repr, row)) for t, row in zip(t_ns.tolist(), vals.tolist())]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def write_mav0(ds: Dataset, mav0: Path) -> None:
    """All streams and calibration of ``ds`` into the (new) folder ``mav0``."""
    s = dataset_to_ns(ds)
    present = ["imu"] + [n for n in ("mag", "range", "vo", "images", "truth") if getattr(ds, n) is not None]
    sim = simulated_streams(ds.meta, present)
    c = ds.calib
    noise = c.imu_noise or ImuConfig(float("nan"), float("nan"), float("nan"), float("nan"))
    _csv(mav0 / "imu0" / "data.csv", IMU_HEADER, s.imu["t_ns"], [s.imu["gyro_rad_s"], s.imu["acc_m_s2"]])
    imu_f = imu_fields(noise) if c.imu_noise is not None else {}
    (mav0 / "imu0" / "sensor.yaml").write_text(
        sensor_yaml("imu", "IMU (uavpose)", np.eye(4), imu_f, "imu" in sim))
    if c.camera is not None or s.images is not None:
        fields = camera_fields(c.camera) if c.camera is not None else {}
        (mav0 / "cam0").mkdir(parents=True, exist_ok=True)
        (mav0 / "cam0" / "sensor.yaml").write_text(
            sensor_yaml("camera", "camera (uavpose)", c.T_BC, fields, "images" in sim))
    if s.images is not None:
        _write_images(mav0 / "cam0", s.images)
    if s.mag is not None:
        _csv(mav0 / "mag0" / "data.csv", MAG_HEADER, s.mag["t_ns"], [s.mag["field_B"]])
        inc = "null" if c.mag_inclination_rad is None else yfloat(c.mag_inclination_rad)
        (mav0 / "mag0" / "sensor.yaml").write_text(sensor_yaml(
            "magnetometer", "magnetometer (uavpose)", np.eye(4),
            {"unit": "uT", "inclination_rad": inc, "declination_rad": yfloat(c.mag_declination_rad)},
            "mag" in sim))
    if s.range is not None:
        _csv(mav0 / "range0" / "data.csv", RANGE_HEADER, s.range["t_ns"], [s.range["range_m"]])
        T_BR = c.T_BR if c.T_BR is not None else np.eye(4)
        (mav0 / "range0" / "sensor.yaml").write_text(sensor_yaml(
            "range", "range sensor, beam along +z (uavpose)", T_BR,
            {"min_range": yfloat(c.range_min_m), "max_range": yfloat(c.range_max_m)}, "range" in sim))
    if s.vo is not None:
        header, cols = VO_HEADER, [s.vo["p_VC"], s.vo["q_VC"], s.vo["segment"]]
        if "t_arrival_ns" in s.vo:
            header += ",latency [ns]"
            cols.append(s.vo["t_arrival_ns"] - s.vo["t_ns"])
        _csv(mav0 / "vo0" / "data.csv", header, s.vo["t_ns"], cols)
        (mav0 / "vo0" / "sensor.yaml").write_text(sensor_yaml(
            "visual_odometry", "camera pose in the VO frame, VO units (uavpose)", np.eye(4), {}, "vo" in sim))
    if s.truth is not None:
        tr = s.truth
        gt = mav0 / "state_groundtruth_estimate0"
        gt.mkdir(parents=True, exist_ok=True)
        t0 = int(tr["t_ns"][0]) if len(tr["t_ns"]) else 0
        traj = Trajectory((tr["t_ns"] - t0) * 1e-9, tr["p_WB"], tr["q_WB"], t0, tr.get("v_WB"),
                          tr.get("b_g"), tr.get("b_a"))
        write_euroc_gt(traj, gt / "data.csv")
        (gt / "sensor.yaml").write_text(sensor_yaml("visual-inertial", "ground truth (uavpose)", np.eye(4),
                                                    {}, "truth" in sim))
    name = str(ds.name).replace("\n", " ")
    (mav0 / "body.yaml").write_text(f"comment: uavpose dataset\nname: {_yaml_str(name)}\nt0_ns: {int(ds.t0_ns)}\n")


def _yaml_str(s: str) -> str:
    return "'" + s.replace("'", "''") + "'"


def _write_images(cam0: Path, images: dict) -> None:
    data = cam0 / "data"
    data.mkdir(parents=True, exist_ok=True)
    names = []
    t_ns = images["t_ns"].tolist()
    if images.get("paths") is not None:
        for t, src in zip(t_ns, images["paths"]):
            name = f"{t}{Path(src).suffix.lower() or '.png'}"
            shutil.copyfile(src, data / name)
            names.append(name)
    else:
        for t, frame in zip(t_ns, images["frames"]):
            name = f"{t}.png"
            (data / name).write_bytes(encode_png_gray(frame))
            names.append(name)
    lines = ["#timestamp [ns],filename"] + [f"{t},{n}" for t, n in zip(t_ns, names)]
    (cam0 / "data.csv").write_text("\n".join(lines) + "\n")
