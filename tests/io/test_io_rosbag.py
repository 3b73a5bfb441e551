"""ROS bags: ROS 1, ROS 2 sqlite3 and mcap give the dataset of the ASL folder; detection; bad bags."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from io_helpers import DATA, make_dataset, max_stream_diff
from uavpose.errors import InputError
from uavpose.io.asl import read_asl, write_asl
from uavpose.io.rosbag import read_bag, select_topics
from uavpose.io.rosbag_write import write_bag

BAGS = [(1, "sqlite3", "rec.bag"), (2, "sqlite3", "rec_db3"), (2, "mcap", "rec_mcap")]


@pytest.fixture(scope="module")
def folder_dataset(tmp_path_factory):
    """A synthetic recording written and read back as an ASL folder (the reference)."""
    d = tmp_path_factory.mktemp("asl")
    write_asl(make_dataset(0, n_imu=600), d / "rec")
    return read_asl(d / "rec")


@pytest.mark.parametrize("version, storage, name", BAGS)
def test_bag_equals_folder(tmp_path, folder_dataset, version, storage, name):
    a = folder_dataset
    write_bag(a, tmp_path / name, version=version, storage=storage)
    b = read_bag(tmp_path / name, calib=a.calib)
    diffs = max_stream_diff(a, b)
    float32_range = diffs.pop("range.range_m")  # sensor_msgs/Range is float32
    assert max(diffs.values()) < 1e-9, diffs
    assert float32_range < 1e-6 * np.nanmax(a.range.range_m)
    assert np.isnan(b.range.range_m[3])
    np.testing.assert_allclose(b.truth.v_WB, a.truth.v_WB, atol=1e-12)
    np.testing.assert_allclose(b.vo.t_arrival_s + (b.t0_ns - a.t0_ns) * 1e-9, a.vo.t_arrival_s, atol=1e-9)
    assert b.meta["topics"]["truth"] == "/ground_truth/odometry" and b.meta["topics"]["vo"] == "/vo0/pose"
    rep = b.meta["read_report"]
    assert rep["imu"]["rows"] == rep["imu"]["used"] == len(a.imu)


def test_frames_and_compressed_images(tmp_path):
    a = make_dataset(1, frames=True)
    write_bag(a, tmp_path / "f.bag", version=1)
    b = read_bag(tmp_path / "f.bag")
    for x, y in zip(a.images.frames, b.images.frames):
        np.testing.assert_array_equal(x, y)
    assert b.calib.range_min_m == pytest.approx(0.2) and b.calib.range_max_m == pytest.approx(6.0)
    write_asl(a, tmp_path / "asl")
    c = read_asl(tmp_path / "asl")  # images as PNG paths -> CompressedImage
    write_bag(c, tmp_path / "c", version=2, storage="mcap")
    skipped = read_bag(tmp_path / "c")
    assert skipped.images is None and skipped.meta["images_skipped"] == 5
    d = read_bag(tmp_path / "c", image_dir=tmp_path / "img")
    for p, q in zip(c.images.paths, d.images.paths):
        assert open(p, "rb").read() == open(q, "rb").read()


def test_imu_only_bag_without_latency(tmp_path):
    a = dataclasses.replace(make_dataset(2, latency=False), mag=None, range=None, truth=None)
    write_bag(a, tmp_path / "x.bag", version=1)
    b = read_bag(tmp_path / "x.bag")
    assert b.mag is None and b.range is None and b.truth is None and b.vo.t_arrival_s is None
    np.testing.assert_array_equal(b.vo.segment, a.vo.segment)


class TestTopicSelection:
    CONNS = {"/imu0": "sensor_msgs/msg/Imu", "/cam0/image_raw": "sensor_msgs/msg/Image",
             "/cam1/image_raw": "sensor_msgs/msg/Image", "/orb/pose": "geometry_msgs/msg/PoseStamped",
             "/vicon/firefly": "geometry_msgs/msg/PoseStamped"}

    def test_ambiguous_names_candidates(self):
        with pytest.raises(InputError, match=r"several images topics \(/cam0/image_raw, /cam1/image_raw\)"):
            select_topics(self.CONNS, None, "b.bag")

    def test_choice_and_skip(self):
        ch = select_topics(self.CONNS, {"images": "/cam0/image_raw"}, "b.bag")
        assert ch["images"] == "/cam0/image_raw" and ch["vo"] == "/orb/pose" and ch["truth"] == "/vicon/firefly"
        assert select_topics(self.CONNS, {"images": None}, "b.bag")["images"] is None

    def test_wrong_choices(self):
        with pytest.raises(InputError, match="'/nope' for vo not in the bag"):
            select_topics(self.CONNS, {"vo": "/nope", "images": None}, "b.bag")
        with pytest.raises(InputError, match="is sensor_msgs/msg/Imu, not one of"):
            select_topics(self.CONNS, {"vo": "/imu0", "images": None}, "b.bag")
        with pytest.raises(InputError, match="no sensor_msgs/Imu topic"):
            select_topics({"/x": "sensor_msgs/msg/Range"}, None, "b.bag")

    def test_two_imus(self, tmp_path):
        with pytest.raises(InputError, match=r"several imu topics \(/a, /b\)"):
            select_topics({"/a": "sensor_msgs/msg/Imu", "/b": "sensor_msgs/msg/Imu"}, None, "b.bag")


def test_unreadable_bags(tmp_path):
    (tmp_path / "junk.bag").write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    with pytest.raises(InputError, match=r"junk.bag: not a readable ROS bag"):
        read_bag(tmp_path / "junk.bag")
    with pytest.raises(InputError, match="not a readable ROS bag"):
        read_bag(tmp_path / "missing_folder")
    a = make_dataset(3, n_imu=200)
    write_bag(a, tmp_path / "t.bag", version=1)
    data = (tmp_path / "t.bag").read_bytes()
    (tmp_path / "trunc.bag").write_bytes(data[:200])  # the first connection is cut: nothing usable
    with pytest.raises(InputError, match="trunc.bag"):
        read_bag(tmp_path / "trunc.bag")  # a bag cut later is read in part: test_io_truncated.py


def test_writer_refuses(tmp_path):
    a = make_dataset(4, n_imu=100)
    with pytest.raises(InputError, match="suffix .bag"):
        write_bag(a, tmp_path / "x", version=1)
    write_bag(a, tmp_path / "y", version=2)
    with pytest.raises(InputError, match="exists already"):
        write_bag(a, tmp_path / "y", version=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["y"]


def test_read_dataset_dispatch(tmp_path, folder_dataset):
    from uavpose.io import dataset_format, read_dataset

    write_bag(folder_dataset, tmp_path / "a.bag", version=1)
    write_bag(folder_dataset, tmp_path / "b", version=2, storage="mcap")
    assert dataset_format(tmp_path / "a.bag") == dataset_format(tmp_path / "b") == "rosbag"
    assert len(read_dataset(tmp_path / "b", calib=folder_dataset.calib).imu) == len(folder_dataset.imu)
    with pytest.raises(InputError, match="not an ASL folder, a ROS bag or a ULog"):
        read_dataset(tmp_path / "nothing.txt")


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.skipif(not (DATA / "euroc_V1_01").is_dir(), reason=f"real data folder {DATA} absent")
def test_euroc_v1_folder_equals_its_bags(tmp_path):
    a = read_asl(DATA / "euroc_V1_01")
    for version, storage, name in BAGS:
        write_bag(a, tmp_path / name, version=version, storage=storage)
        b = read_bag(tmp_path / name, calib=a.calib, image_dir=tmp_path / f"img_{name}")
        assert b.t0_ns == a.t0_ns
        assert max(max_stream_diff(a, b, {"imu": ("gyro_rad_s", "acc_m_s2")}).values()) == 0.0
        np.testing.assert_array_equal(b.images.t_s, a.images.t_s)
        assert all(open(p, "rb").read() == open(q, "rb").read() for p, q in zip(a.images.paths, b.images.paths))


def test_other_message_types_and_bad_messages(tmp_path):
    """PoseWithCovarianceStamped as VO, rgb8 Image, inf range, one non-unit quaternion (malformed)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    def hdr(t, frame=""):
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=100 + t // 10**9, nanosec=t % 10**9), frame_id=frame)
    def v3(x, y, z):
        return T["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)
    with Writer(tmp_path / "b", version=9) as w:
        c_imu = w.add_connection("/imu", "sensor_msgs/msg/Imu", typestore=ts)
        c_vo = w.add_connection("/slam/pose", "geometry_msgs/msg/PoseWithCovarianceStamped", typestore=ts)
        c_img = w.add_connection("/cam", "sensor_msgs/msg/Image", typestore=ts)
        c_rng = w.add_connection("/sonar", "sensor_msgs/msg/Range", typestore=ts)
        z9 = np.zeros(9)
        q0 = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0)
        for i in range(300):
            t = i * 5_000_000
            m = T["sensor_msgs/msg/Imu"](header=hdr(t), orientation=q0, orientation_covariance=z9, angular_velocity=v3(0.0, 0.0, 0.1),
                                        angular_velocity_covariance=z9, linear_acceleration=v3(0.0, 0.0, 9.8), linear_acceleration_covariance=z9)
            w.write(c_imu, t, ts.serialize_cdr(m, "sensor_msgs/msg/Imu"))
        for i in range(200):
            t = i * 5_000_000
            q = T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=2.0 if i == 7 else 1.0)
            pose = T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(i), y=0.0, z=0.0), orientation=q)
            m = T["geometry_msgs/msg/PoseWithCovarianceStamped"](header=hdr(t, "map" if i < 100 else "map2"),
                                                                pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)))
            w.write(c_vo, t, ts.serialize_cdr(m, "geometry_msgs/msg/PoseWithCovarianceStamped"))
        rgb = np.zeros((2, 3, 3), np.uint8)
        rgb[..., 0] = 255  # pure red
        m = T["sensor_msgs/msg/Image"](header=hdr(0), height=2, width=3, encoding="rgb8", is_bigendian=0, step=9, data=rgb.reshape(-1))
        w.write(c_img, 0, ts.serialize_cdr(m, "sensor_msgs/msg/Image"))
        for i, r in enumerate([1.0, float("inf"), 2.0]):
            m = T["sensor_msgs/msg/Range"](header=hdr(i * 50_000_000), radiation_type=0, field_of_view=0.3, min_range=0.3,
                                          max_range=4.0, range=r)
            w.write(c_rng, i * 50_000_000, ts.serialize_cdr(m, "sensor_msgs/msg/Range"))
    b = read_bag(tmp_path / "b")
    assert b.t0_ns == 100 * 10**9 and len(b.imu) == 300
    assert len(b.vo) == 199 and b.meta["read_report"]["vo"]["malformed"] == 1
    assert "message 8" in b.meta["read_report"]["vo"]["first_problem"]
    np.testing.assert_array_equal(np.unique(b.vo.segment), [0, 1])
    assert b.vo.segment[98] == 0 and b.vo.segment[99] == 1  # frame_id changed at message 101
    np.testing.assert_array_equal(b.images.frames[0], np.full((2, 3), 76, np.uint8))  # 0.299 * 255
    assert np.isnan(b.range.range_m[1]) and b.calib.range_max_m == pytest.approx(4.0)
