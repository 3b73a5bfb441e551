"""ASL folders: round trip of every stream and the calibration, bad input, the real EuRoC folders."""

from __future__ import annotations

import dataclasses
import logging
import shutil

import numpy as np
import pytest

from io_helpers import DATA, make_dataset, max_stream_diff
from uavpose.dataset import Dataset, Truth
from uavpose.errors import InputError
from uavpose.io.asl import read_asl, write_asl
from uavpose.io.trajectory import read_trajectory

V1 = DATA / "euroc_V1_01"
needs_v1 = pytest.mark.skipif(not V1.is_dir(), reason=f"real data folder {V1} absent")


def _assert_same(a: Dataset, b: Dataset) -> None:
    diffs = max_stream_diff(a, b)
    for k, v in diffs.items():
        assert v < (1e-9 if k.endswith(".t_s") else 1e-15), (k, v)
    assert b.t0_ns == a.t0_ns
    ca, cb = a.calib, b.calib
    np.testing.assert_array_equal(ca.T_BC, cb.T_BC)
    np.testing.assert_array_equal(ca.T_BR, cb.T_BR)
    assert (ca.camera, ca.imu_noise, ca.range_min_m, ca.range_max_m) == (cb.camera, cb.imu_noise, cb.range_min_m, cb.range_max_m)
    assert (ca.mag_inclination_rad, ca.mag_declination_rad) == (cb.mag_inclination_rad, cb.mag_declination_rad)
    np.testing.assert_array_equal(a.truth.v_WB, b.truth.v_WB)
    np.testing.assert_array_equal(a.truth.b_g, b.truth.b_g)
    np.testing.assert_allclose(b.vo.t_arrival_s, a.vo.t_arrival_s, atol=1e-9)


class TestRoundTrip:
    def test_all_streams(self, tmp_path):
        a = make_dataset(0, frames=True)
        write_asl(a, tmp_path / "rec")
        b = read_asl(tmp_path / "rec")
        _assert_same(a, b)
        assert b.name == a.name and b.meta["simulated"] is True
        assert b.meta["simulated_streams"] == ["images", "imu", "mag", "range", "truth", "vo"]
        assert len(b.images) == 5 and b.images.paths[0].endswith(".png")
        assert sum(r["rows"] for r in b.meta["read_report"].values()) == \
            len(b.imu) + len(b.mag) + len(b.range) + len(b.vo) + len(b.truth) + len(b.images)
        c_dir = tmp_path / "rec2"
        write_asl(b, c_dir)  # paths now: copied files
        _assert_same(b, read_asl(c_dir / "mav0"))  # DIR/mav0 accepted too

    def test_png_frames_decode_to_the_same_pixels(self, tmp_path):
        cv2 = pytest.importorskip("cv2")
        a = make_dataset(1, frames=True)
        write_asl(a, tmp_path / "rec")
        b = read_asl(tmp_path / "rec")
        for f, p in zip(a.images.frames, b.images.paths):
            np.testing.assert_array_equal(cv2.imread(p, cv2.IMREAD_UNCHANGED), f)

    def test_not_simulated_and_no_optional_streams(self, tmp_path):
        a = make_dataset(2)
        a = dataclasses.replace(a, mag=None, range=None, vo=None, truth=None, meta={})
        write_asl(a, tmp_path / "r")
        b = read_asl(tmp_path / "r")
        assert b.meta["simulated"] is False and b.mag is None and b.vo is None and b.truth is None
        assert "simulated" not in (tmp_path / "r/mav0/imu0/sensor.yaml").read_text()

    def test_overwrite_and_atomicity(self, tmp_path):
        a = make_dataset(3)
        write_asl(a, tmp_path / "r")
        with pytest.raises(InputError, match="exists already"):
            write_asl(a, tmp_path / "r")
        broken = dataclasses.replace(a, images=dataclasses.replace(make_dataset(3, frames=True).images,
                                                                   frames=[np.zeros((2, 2))] * 5))
        with pytest.raises(InputError, match="uint8"):
            write_asl(broken, tmp_path / "r", overwrite=True)
        assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no temporary folder left
        _assert_same(a, read_asl(tmp_path / "r"))  # the old one is intact
        write_asl(make_dataset(4), tmp_path / "r", overwrite=True)
        assert read_asl(tmp_path / "r").name == "synthetic_4"


def _rec(tmp_path, seed=0):
    a = make_dataset(seed)
    write_asl(a, tmp_path / "r")
    return a, tmp_path / "r" / "mav0"


def _edit(path, fn):
    lines = path.read_text().splitlines()
    path.write_text("\n".join(fn(lines)) + "\n")


class TestBadInput:
    def test_missing_imu(self, tmp_path):
        _, mav0 = _rec(tmp_path)
        (mav0 / "imu0" / "data.csv").unlink()
        with pytest.raises(InputError, match=r"mav0: no imu0/data.csv"):
            read_asl(tmp_path / "r")
        assert len(read_asl(tmp_path / "r", require_imu=False).imu) == 0

    def test_not_a_folder(self, tmp_path):
        with pytest.raises(InputError, match="not an ASL folder"):
            read_asl(tmp_path)

    def test_gyro_header_in_degrees(self, tmp_path):
        _, mav0 = _rec(tmp_path)
        _edit(mav0 / "imu0/data.csv", lambda ls: [ls[0].replace("[rad s^-1]", "[deg s^-1]")] + ls[1:])
        with pytest.raises(InputError, match=r"imu0/data.csv: gyro unit \[deg s\^-1\] is not rad/s"):
            read_asl(mav0)

    def test_gyro_values_in_degrees(self, tmp_path):
        _, mav0 = _rec(tmp_path)
        def scale(ls):
            out = [ls[0]]
            for ln in ls[1:]:
                f = ln.split(",")
                out.append(",".join([f[0]] + [repr(float(x) * 180 / np.pi) for x in f[1:4]] + f[4:]))
            return out
        _edit(mav0 / "imu0/data.csv", scale)
        with pytest.raises(InputError, match="implausible for rad/s"):
            read_asl(mav0)

    def test_acc_in_g(self, tmp_path):
        _, mav0 = _rec(tmp_path)
        _edit(mav0 / "imu0/data.csv", lambda ls: [ls[0]] + [",".join(ln.split(",")[:4] + [repr(float(x) / 9.81) for x in ln.split(",")[4:]]) for ln in ls[1:]])
        with pytest.raises(InputError, match="in g"):
            read_asl(mav0)

    def test_imu_gap(self, tmp_path, caplog):
        _, mav0 = _rec(tmp_path)
        _edit(mav0 / "imu0/data.csv", lambda ls: ls[:100] + ls[110:])  # 55 ms: counted, warned
        with caplog.at_level(logging.WARNING):
            ds = read_asl(mav0)
        assert ds.meta["read_report"]["imu0"]["gaps"] == 1 and "IMU gaps" in caplog.text
        _edit(mav0 / "imu0/data.csv", lambda ls: ls[:100] + [f"{int(ln.split(',')[0]) + 2_000_000_000}," + ln.split(",", 1)[1] for ln in ls[100:]])
        with pytest.raises(InputError, match=r"imu0/data.csv: line 101: IMU gap of 2\.0"):
            read_asl(mav0)

    def test_mag_units(self, tmp_path):
        a, mav0 = _rec(tmp_path)
        _edit(mav0 / "mag0/data.csv", lambda ls: ["#timestamp [ns],m_x [G],m_y [G],m_z [G]"] +
              [",".join([ln.split(",")[0]] + [repr(float(x) / 100) for x in ln.split(",")[1:]]) for ln in ls[1:]])
        np.testing.assert_allclose(read_asl(mav0).mag.field_B, a.mag.field_B, rtol=1e-12)
        _edit(mav0 / "mag0/data.csv", lambda ls: ["#timestamp [ns],m_x [furlong],m_y,m_z"] + ls[1:])
        with pytest.raises(InputError, match=r"unknown magnetometer unit \[furlong\]"):
            read_asl(mav0)
        _edit(mav0 / "mag0/data.csv", lambda ls: ["#timestamp [ns],m_x,m_y,m_z"] + ls[1:])  # gauss values, no unit
        with pytest.raises(InputError, match="implausible"):
            read_asl(mav0)

    def test_vo_header_and_range(self, tmp_path):
        _, mav0 = _rec(tmp_path)
        _edit(mav0 / "vo0/data.csv", lambda ls: [ls[0].replace("q_w", "q_a")] + ls[1:])
        with pytest.raises(InputError, match=r"vo0/data.csv: header lacks column\(s\) q_w"):
            read_asl(mav0)
        _, mav0 = _rec(tmp_path / "b")
        _edit(mav0 / "range0/data.csv", lambda ls: ls[:5] + [ls[5].split(",")[0] + ",-1.0"] + ls[6:])
        with pytest.raises(InputError, match=r"range0/data.csv: line 6: negative range"):
            read_asl(mav0)

    def test_bad_yaml(self, tmp_path):
        _, mav0 = _rec(tmp_path)
        (mav0 / "cam0/sensor.yaml").write_text("T_BS: [1, 2\n")
        with pytest.raises(InputError, match=r"cam0/sensor.yaml: not valid YAML"):
            read_asl(mav0)
        (mav0 / "cam0/sensor.yaml").write_text("T_BS: {data: [1, 2, 3]}\nintrinsics: [1, 1, 1, 1]\nresolution: [2, 2]\n")
        with pytest.raises(InputError, match=r"cam0/sensor.yaml: T_BS: expected 16 numbers"):
            read_asl(mav0)


@pytest.fixture(scope="module")
def v1():
    return read_asl(V1)


@pytest.mark.data
@needs_v1
class TestEurocReal:
    def test_imu_and_calibration(self, v1):
        assert len(v1.imu) == 29120 and v1.t0_ns == 1403715273262142976
        # README: first stamp with w_z = 0.0774926, the 10th row 1403715273307142912 with w_z = 0.079587
        assert v1.imu.gyro_rad_s[0, 2] == pytest.approx(0.0774926, abs=1e-7)
        assert v1.imu.t_s[9] == pytest.approx((1403715273307142912 - 1403715273262142976) * 1e-9, abs=1e-12)
        assert v1.imu.gyro_rad_s[9, 2] == pytest.approx(0.079587, abs=1e-6)
        assert v1.imu.t_s[-1] == pytest.approx(145.595, abs=1e-3)
        assert v1.meta["read_report"]["imu0"] == {"rows": 29120, "used": 29120, "malformed": 0, "duplicate": 0,
                                                  "backwards": 0, "gaps": 0, "first_problem": ""}
        cam = v1.calib.camera
        assert (cam.width, cam.height, cam.fx, cam.distortion_model) == (752, 480, 458.654, "radtan")
        assert v1.calib.T_BC[0, 1] == pytest.approx(-0.999880929698)
        assert v1.calib.imu_noise.gyroscope_noise_density == pytest.approx(1.6968e-4)
        assert len(v1.images) == 10 and v1.images.t_s[0] == 0.0

    def test_vicon2gt_as_state_groundtruth(self, v1, tmp_path):
        gt = read_trajectory(V1 / "groundtruth_alternatives/openvins_vicon2gt_V1_01_easy.csv").with_epoch(v1.t0_ns)
        ds = dataclasses.replace(v1, truth=Truth(gt.t_s, gt.p, gt.q_wxyz, gt.v, gt.b_a, gt.b_g))
        write_asl(ds, tmp_path / "v1")
        back = read_asl(tmp_path / "v1")
        _assert_truth = max_stream_diff(ds, back, {"imu": ("gyro_rad_s",), "truth": ("p_WB", "q_WB", "v_WB", "b_a", "b_g")})
        assert max(_assert_truth.values()) < 1e-9
        assert len(back.truth) == 2895 and back.truth.b_g[0, 2] == pytest.approx(0.0770299)
        assert all(open(a, "rb").read() == open(b, "rb").read() for a, b in zip(v1.images.paths, back.images.paths))

    def test_original_yaml_header_accepted(self, tmp_path):
        shutil.copytree(V1 / "mav0/cam0", tmp_path / "mav0/cam0")
        shutil.copytree(V1 / "mav0/imu0", tmp_path / "mav0/imu0")
        y = tmp_path / "mav0/cam0/sensor.yaml"
        y.chmod(0o644)
        y.write_text("%YAML:1.0\n" + y.read_text())
        assert read_asl(tmp_path).calib.camera.fy == 457.296

    def test_mh01_without_imu(self):
        mh = DATA / "euroc_MH_01"
        with pytest.raises(InputError, match="no imu0/data.csv"):
            read_asl(mh)
        ds = read_asl(mh, require_imu=False)
        assert len(ds.images) == 280 and ds.images.paths[0].endswith(".jpg")
        assert ds.t0_ns == 1403636584763555584
