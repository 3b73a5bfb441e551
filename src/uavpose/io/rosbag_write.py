"""Write a :class:`Dataset` as a ROS 1 ``.bag`` or a ROS 2 bag (sqlite3 or mcap) with ``rosbags``.

The inverse of :func:`uavpose.io.rosbag.read_bag` for tests and conversions. Message stamps and
record times are the sample times (VO: record time = ``t_arrival`` when known). What a bag cannot
carry: the calibration (pass it to ``read_bag``), the truth biases (Odometry has no field), and
full precision of the range (``sensor_msgs/Range`` is float32). VO segments go into
``header.frame_id = "vo_map_<segment>"``; images with paths as ``CompressedImage`` (the file's
bytes), in-memory frames as mono8 ``Image``. Atomic: written under a temporary name, then renamed.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import Dataset
from ..errors import InputError
from ..geometry import quats_to_rots
from .assemble import dataset_to_ns

DEFAULT_TOPICS = {"imu": "/imu0", "mag": "/mag0", "range": "/range0", "images": "/cam0/image_raw",
                  "vo": "/vo0/pose", "truth": "/ground_truth/odometry"}


def write_bag(ds: Dataset, path: str | Path, version: int = 2, storage: str = "sqlite3",
              topics: dict[str, str] | None = None) -> Path:
    """Write ``ds`` to ``path`` (ROS 1: a ``.bag`` file; ROS 2: a folder). Returns ``path``."""
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    if version not in (1, 2) or storage not in ("sqlite3", "mcap"):
        raise InputError(f"{path}: version must be 1 or 2 and storage sqlite3 or mcap")
    if version == 1 and path.suffix != ".bag":
        raise InputError(f"{path}: a ROS 1 bag needs the suffix .bag")
    if path.exists():
        raise InputError(f"{path}: exists already")
    names = {**DEFAULT_TOPICS, **(topics or {})}
    ts = get_typestore(Stores.ROS1_NOETIC if version == 1 else Stores.ROS2_HUMBLE)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent))
    try:
        target = tmp / path.name
        if version == 1:
            from rosbags.rosbag1 import Writer as Writer1

            writer = Writer1(target)
            ser = ts.serialize_ros1
        else:
            from rosbags.rosbag2 import StoragePlugin, Writer as Writer2

            plugin = StoragePlugin.SQLITE3 if storage == "sqlite3" else StoragePlugin.MCAP
            writer = Writer2(target, version=9, storage_plugin=plugin)
            ser = ts.serialize_cdr
        with writer:
            for topic, msgtype, rec_ns, msg in sorted(_messages(ds, ts, names), key=lambda m: m[2]):
                conn = _connection(writer, topic, msgtype, ts)
                writer.write(conn, int(rec_ns), ser(msg, msgtype))
        os.replace(target, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def _connection(writer: Any, topic: str, msgtype: str, ts: Any) -> Any:
    cache = writer.__dict__.setdefault("_uavpose_conns", {})
    if topic not in cache:
        cache[topic] = writer.add_connection(topic, msgtype, typestore=ts)
    return cache[topic]


def _messages(ds: Dataset, ts: Any, names: dict[str, str]):
    """(topic, msgtype, record time ns, message) for every sample of ``ds``."""
    T = ts.types
    s = dataset_to_ns(ds)
    ros1 = "seq" in T["std_msgs/msg/Header"].__dataclass_fields__

    def header(t: int, frame: str) -> Any:
        stamp = T["builtin_interfaces/msg/Time"](sec=int(t // 1_000_000_000), nanosec=int(t % 1_000_000_000))
        return T["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id=frame) if ros1 else \
            T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    def vec(v: np.ndarray) -> Any:
        return T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quat(q: np.ndarray) -> Any:
        return T["geometry_msgs/msg/Quaternion"](x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))

    def pose(p: np.ndarray, q: np.ndarray) -> Any:
        return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(p[0]), y=float(p[1]), z=float(p[2])),
                                           orientation=quat(q))

    zeros9, zeros36 = np.zeros(9), np.zeros(36)
    identity = np.array([1.0, 0.0, 0.0, 0.0])
    for t, w, a in zip(s.imu["t_ns"].tolist(), s.imu["gyro_rad_s"], s.imu["acc_m_s2"]):
        msg = T["sensor_msgs/msg/Imu"](header=header(t, "imu"), orientation=quat(identity),
                                      orientation_covariance=np.array([-1.0] + [0.0] * 8), angular_velocity=vec(w),
                                      angular_velocity_covariance=zeros9, linear_acceleration=vec(a),
                                      linear_acceleration_covariance=zeros9)
        yield names["imu"], "sensor_msgs/msg/Imu", t, msg
    if s.mag is not None:
        for t, m in zip(s.mag["t_ns"].tolist(), s.mag["field_B"]):
            msg = T["sensor_msgs/msg/MagneticField"](header=header(t, "imu"), magnetic_field=vec(m * 1e-6),
                                                    magnetic_field_covariance=zeros9)
            yield names["mag"], "sensor_msgs/msg/MagneticField", t, msg
    if s.range is not None:
        lo, hi = ds.calib.range_min_m, ds.calib.range_max_m
        for t, r in zip(s.range["t_ns"].tolist(), s.range["range_m"].tolist()):
            msg = T["sensor_msgs/msg/Range"](header=header(t, "range"), radiation_type=0, field_of_view=0.5,
                                            min_range=lo, max_range=hi, range=float(r))
            yield names["range"], "sensor_msgs/msg/Range", t, msg
    if s.vo is not None:
        rec = s.vo.get("t_arrival_ns", s.vo["t_ns"])
        for t, tr, p, q, seg in zip(s.vo["t_ns"].tolist(), rec.tolist(), s.vo["p_VC"], s.vo["q_VC"], s.vo["segment"]):
            msg = T["geometry_msgs/msg/PoseStamped"](header=header(t, f"vo_map_{int(seg)}"), pose=pose(p, q))
            yield names["vo"], "geometry_msgs/msg/PoseStamped", tr, msg
    if s.truth is not None:
        tr_ = s.truth
        v_W = tr_["v_WB"] if tr_.get("v_WB") is not None else np.zeros_like(tr_["p_WB"])
        v_B = np.einsum("nji,nj->ni", quats_to_rots(tr_["q_WB"]), v_W)
        for t, p, q, v in zip(tr_["t_ns"].tolist(), tr_["p_WB"], tr_["q_WB"], v_B):
            msg = T["nav_msgs/msg/Odometry"](
                header=header(t, "world"), child_frame_id="body",
                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(p, q), covariance=zeros36),
                twist=T["geometry_msgs/msg/TwistWithCovariance"](
                    twist=T["geometry_msgs/msg/Twist"](linear=vec(v), angular=vec(np.zeros(3))), covariance=zeros36))
            yield names["truth"], "nav_msgs/msg/Odometry", t, msg
    if s.images is not None:
        yield from _image_messages(s.images, T, header, names["images"])


def _image_messages(images: dict, T: Any, header: Any, topic: str):
    t_list = images["t_ns"].tolist()
    if images.get("paths") is not None:
        for t, p in zip(t_list, images["paths"]):
            fmt = "png" if Path(p).suffix.lower() == ".png" else "jpeg"
            data = np.frombuffer(Path(p).read_bytes(), dtype=np.uint8)
            msg = T["sensor_msgs/msg/CompressedImage"](header=header(t, "cam0"), format=fmt, data=data)
            yield topic + "/compressed", "sensor_msgs/msg/CompressedImage", t, msg
    else:
        for t, f in zip(t_list, images["frames"]):
            f = np.ascontiguousarray(f, dtype=np.uint8)
            msg = T["sensor_msgs/msg/Image"](header=header(t, "cam0"), height=f.shape[0], width=f.shape[1],
                                            encoding="mono8", is_bigendian=0, step=f.shape[1], data=f.reshape(-1))
            yield topic, "sensor_msgs/msg/Image", t, msg
