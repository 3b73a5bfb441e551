"""A bag never stops on one bad topic: a topic of invalid messages (zero quaternions, NaN, none at
all) is skipped with one warning naming it, the run goes on with the rest; ``--topic NAME=ROLE``
and ``--skip-topic NAME``."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from uavpose.app.options import topic_choices
from uavpose.errors import InputError, UavposeError
from uavpose.io.rosbag import read_bag

N_IMU = 600  # 3 s at 200 Hz, still


def write_bag_with(path, bad: str | None, version: int = 2):
    """IMU (still), a good magnetometer, and one more topic: ``bad`` = "zero_quaternion" (an
    Odometry of zero quaternions, the AR.Drone case), "nan" (a magnetometer of NaN), "empty" (a
    range topic with no message), or None (a good Odometry)."""
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE if version == 2 else Stores.ROS1_NOETIC)
    T = ts.types
    if version == 2:
        from rosbags.rosbag2 import Writer
        writer, ser = Writer(path, version=9), ts.serialize_cdr
    else:
        from rosbags.rosbag1 import Writer
        writer, ser = Writer(path), ts.serialize_ros1

    def hdr(t):
        kw = {"seq": 0} if version == 1 else {}
        return T["std_msgs/msg/Header"](**kw, stamp=T["builtin_interfaces/msg/Time"](sec=100 + t // 10**9, nanosec=t % 10**9),
                                        frame_id="odom")

    def v3(x, y, z):
        return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)

    z9, rng = np.zeros(9), np.random.default_rng(1)
    with writer as w:
        conns = {name: w.add_connection(name, mt, typestore=ts) for name, mt in (
            ("/imu", "sensor_msgs/msg/Imu"), ("/mag", "sensor_msgs/msg/MagneticField"))}
        if bad in ("zero_quaternion", None):
            conns["/odom"] = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=ts)
        if bad == "nan":
            conns["/mag2"] = w.add_connection("/mag2", "sensor_msgs/msg/MagneticField", typestore=ts)
        if bad == "empty":
            conns["/sonar"] = w.add_connection("/sonar", "sensor_msgs/msg/Range", typestore=ts)
        q1 = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        msgs = []
        for i in range(N_IMU):
            t = i * 5_000_000
            g, a = rng.normal(0, 1e-3, 3), np.array([0, 0, 9.81]) + rng.normal(0, 1e-2, 3)
            msgs.append((t, "/imu", T["sensor_msgs/msg/Imu"](header=hdr(t), orientation=q1, orientation_covariance=z9,
                         angular_velocity=v3(*g), angular_velocity_covariance=z9, linear_acceleration=v3(*a),
                         linear_acceleration_covariance=z9), "sensor_msgs/msg/Imu"))
        for i in range(N_IMU // 4):
            t = i * 20_000_000
            for name, f in (("/mag", (2e-5, 0.0, -4e-5)), ("/mag2", (np.nan, np.nan, np.nan))):
                if name in conns:
                    msgs.append((t, name, T["sensor_msgs/msg/MagneticField"](header=hdr(t), magnetic_field=v3(*f),
                                 magnetic_field_covariance=z9), "sensor_msgs/msg/MagneticField"))
            if "/odom" in conns:
                q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=0.0 if bad else 1.0)
                pose = T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0), orientation=q), covariance=np.zeros(36))
                twist = T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
                    linear=v3(0.0, 0.0, 0.0), angular=v3(0.0, 0.0, 0.0)), covariance=np.zeros(36))
                msgs.append((t, "/odom", T["nav_msgs/msg/Odometry"](header=hdr(t), child_frame_id="base", pose=pose,
                             twist=twist), "nav_msgs/msg/Odometry"))
        for t, name, msg, mt in sorted(msgs, key=lambda m: m[0]):
            w.write(conns[name], t, ser(msg, mt))
    return path


def skipped_warnings(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING and "skipped" in r.getMessage()]


@pytest.mark.parametrize("version", [1, 2])
@pytest.mark.parametrize("bad, topic, reason", [("zero_quaternion", "/odom", "quaternion [0.0, 0.0, 0.0, 0.0] is not unit"),
                                                ("nan", "/mag2", "non-finite"), ("empty", "/sonar", "no data rows")])
def test_a_topic_of_invalid_messages_is_skipped_with_one_warning(tmp_path, caplog, version, bad, topic, reason):
    path = write_bag_with(tmp_path / ("b.bag" if version == 1 else "b"), bad, version)
    picks = {"topics": {"mag": "/mag"}} if bad == "nan" else {}  # two magnetometers: the good one chosen...
    if bad == "nan":  # ...and the bad one picked for the role instead: skipped, not fatal
        picks = {"topics": {"mag": "/mag2"}}
    with caplog.at_level(logging.WARNING):
        ds = read_bag(path, **picks)
    warned = skipped_warnings(caplog)
    assert len(warned) == 1 and topic in warned[0] and reason in warned[0]
    assert len(ds.imu) == N_IMU and topic in ds.meta["topics_skipped"]
    assert ds.vo is None and ds.range is None
    if bad != "nan":
        assert ds.mag is not None and len(ds.mag) == N_IMU // 4  # the rest is read


def test_a_good_bag_skips_nothing_and_says_nothing(tmp_path, caplog):
    path = write_bag_with(tmp_path / "b", None)
    with caplog.at_level(logging.WARNING):
        ds = read_bag(path)
    assert skipped_warnings(caplog) == [] and "topics_skipped" not in ds.meta
    assert ds.vo is not None and len(ds.vo) == N_IMU // 4


def test_skip_topic_and_topic_for_a_role(tmp_path):
    path = write_bag_with(tmp_path / "b", None)
    ds = read_bag(path, skip_topics=("/odom",))
    assert ds.vo is None and ds.mag is not None
    ds = read_bag(path, topics={"truth": "/odom"})  # by name it would be VO
    assert ds.truth is not None and ds.vo is None
    with pytest.raises(InputError, match="--skip-topic /nope: not in the bag"):
        read_bag(path, skip_topics=("/nope",))
    with pytest.raises(InputError, match=r"no sensor_msgs/Imu topic"):
        read_bag(path, skip_topics=("/imu",))


def test_topic_options_are_checked_by_name():
    assert topic_choices(["/odom=vo", "/imu0=imu"], ["/cam"]) == {"topics": {"vo": "/odom", "imu": "/imu0"},
                                                                  "skip_topics": ("/cam",)}
    assert topic_choices([], []) == {}
    assert topic_choices(["/a=b=vo"], [])["topics"] == {"vo": "/a=b"}
    for args, match in ((["noequals"], "expected NAME=ROLE"), (["/x=pose"], "unknown role 'pose'"),
                        (["/a=vo", "/b=vo"], "role vo already"), (["/a=vo", "/a=truth"], "already has a role")):
        with pytest.raises(UavposeError, match=match):
            topic_choices(args, [])
    with pytest.raises(UavposeError, match="--skip-topic /a: also given"):
        topic_choices(["/a=vo"], ["/a"])


def test_run_goes_on_with_the_rest(tmp_path, capsys, caplog):
    """``uavpose run`` on a bag whose odometry holds only zero quaternions: exit 0, the topic named
    once, the sensor report says it was skipped."""
    import json

    from uavpose.cli import main

    path = write_bag_with(tmp_path / "b", "zero_quaternion")
    with caplog.at_level(logging.WARNING):
        code = main(["run", str(path), "--out", str(tmp_path / "out")])
    out = capsys.readouterr().out
    assert code == 0
    assert [m for m in skipped_warnings(caplog) if "/odom" in m] == skipped_warnings(caplog) and len(skipped_warnings(caplog)) == 1
    assert "vo     topic /odom: skipped by the reader" in out
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert any(r["source"] == "/odom" and not r["fused"] for r in summary["sensors"])
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        code = main(["run", str(path), "--out", str(tmp_path / "out2"), "--skip-topic", "/odom"])
    assert code == 0 and skipped_warnings(caplog) == []
