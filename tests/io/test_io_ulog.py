"""PX4 ULog: a ULog written by the test helper is read; FRD -> FLU; units; instance choice; bad files."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from io_ulog_writer import T0_US, px4_topics, write_ulog
from uavpose.errors import InputError
from uavpose.geometry import quat_to_rot
from uavpose.io.ulog import read_ulog, ulog_streams


def test_read_written_ulog(tmp_path):
    topics, gyro, acc = px4_topics()
    write_ulog(tmp_path / "a.ulg", topics)
    ds = read_ulog(tmp_path / "a.ulg")
    assert ds.t0_ns == T0_US * 1000 and len(ds.imu) == 400
    np.testing.assert_allclose(ds.imu.gyro_rad_s, gyro * [1, -1, -1], rtol=1e-7)
    np.testing.assert_allclose(ds.imu.acc_m_s2[:, 2], -acc[:, 2], rtol=1e-7)
    assert np.median(ds.imu.acc_m_s2[:, 2]) == pytest.approx(9.81, abs=0.05)  # FLU: +g on z at rest
    np.testing.assert_allclose(ds.mag.field_B[0], [20.0, -5.0, -40.0], rtol=1e-6)  # gauss -> uT, FRD -> FLU
    assert ds.mag.t_s[1] == pytest.approx(0.02)  # timestamp_sample used
    assert np.isnan(ds.range.range_m[3]) and ds.range.range_m[4] == pytest.approx(1.5)
    assert ds.calib.range_min_m == pytest.approx(0.2) and ds.calib.range_max_m == pytest.approx(6.0)
    np.testing.assert_array_equal(ds.calib.T_BR, np.diag([1.0, -1, -1, 1]))
    np.testing.assert_array_equal(ds.calib.T_BC, np.eye(4))
    assert ds.vo.t_s[1] == pytest.approx(0.04) and ds.vo.p_VC[2, 0] == pytest.approx(1.0)
    # the FLU body's x axis, in the VO (NED) frame, is the FRD x axis: yawed 0.5 rad
    R_VB = quat_to_rot(ds.vo.q_VC[0])
    np.testing.assert_allclose(R_VB[:, 0], [np.cos(0.5), np.sin(0.5), 0.0], atol=1e-6)
    np.testing.assert_allclose(R_VB[:, 2], [0.0, 0.0, -1.0], atol=1e-6)  # FLU z up = -down
    assert set(ds.meta["read_report"]) == {"sensor_combined", "vehicle_magnetometer", "distance_sensor",
                                           "vehicle_visual_odometry"}


def test_nan_sample_dropped_and_counted(tmp_path):
    topics, _, _ = px4_topics(bad_row=7)
    write_ulog(tmp_path / "a.ulg", topics)
    rep = read_ulog(tmp_path / "a.ulg").meta["read_report"]["sensor_combined"]
    assert (rep["rows"], rep["used"], rep["malformed"]) == (400, 399, 1) and "sample 8" in rep["first_problem"]


def test_missing_imu_and_bad_files(tmp_path):
    topics, _, _ = px4_topics()
    del topics["sensor_combined"]
    write_ulog(tmp_path / "a.ulg", topics)
    with pytest.raises(InputError, match="a.ulg: no sensor_combined topic"):
        read_ulog(tmp_path / "a.ulg")
    (tmp_path / "b.ulg").write_bytes(b"not a ulog at all" * 3)
    with pytest.raises(InputError, match="b.ulg: not a readable ULog"):
        read_ulog(tmp_path / "b.ulg")
    with pytest.raises(InputError, match="no such ULog file"):
        read_ulog(tmp_path / "c.ulg")


def test_truncated_ulog_still_reads_or_fails_cleanly(tmp_path):
    topics, _, _ = px4_topics()
    write_ulog(tmp_path / "a.ulg", topics)
    data = (tmp_path / "a.ulg").read_bytes()
    (tmp_path / "t.ulg").write_bytes(data[: int(len(data) * 0.7)])
    ds = read_ulog(tmp_path / "t.ulg")
    assert 0 < len(ds.imu) < 400


def _item(name, data, multi_id=0):
    return SimpleNamespace(name=name, multi_id=multi_id, data={k: np.asarray(v) for k, v in data.items()})


def _sc(n=50):
    d = {"timestamp": T0_US + 5000 * np.arange(n)}
    for i in range(3):
        d[f"gyro_rad[{i}]"] = np.zeros(n)
        d[f"accelerometer_m_s2[{i}]"] = np.full(n, -9.81 if i == 2 else 0.0)
    return _item("sensor_combined", d)


def _dist(orientation, multi_id):
    return _item("distance_sensor", {"timestamp": T0_US + 50000 * np.arange(5), "current_distance": np.ones(5),
                                     "orientation": np.full(5, orientation)}, multi_id)


class TestMapping:
    def test_downward_instance_chosen(self):
        s, calib = ulog_streams([_sc(), _dist(0, 0), _dist(25, 1)])
        assert len(s.range["t_ns"]) == 5 and "T_BR" in calib

    def test_no_downward_instance_skips_the_range(self):
        s, calib = ulog_streams([_sc(), _dist(0, 0), _dist(2, 1)], "x.ulg")  # the run goes on without it
        assert s.range is None and "T_BR" not in calib
        assert "2 distance_sensor instances (0, 1) and 0 facing down" in calib["_skipped"]["distance_sensor"]

    def test_legacy_sensor_mag_and_xyz_odometry(self):
        mag = _item("sensor_mag", {"timestamp": T0_US + 20000 * np.arange(5), "x": np.full(5, 0.3),
                                   "y": np.zeros(5), "z": np.full(5, 0.3)})
        vo = _item("vehicle_visual_odometry", {"timestamp": T0_US + 40000 * np.arange(4), "x": np.arange(4.0),
                                               "y": np.zeros(4), "z": np.zeros(4), **{f"q[{i}]": np.full(4, float(i == 0)) for i in range(4)}})
        s, _ = ulog_streams([_sc(), mag, vo])
        np.testing.assert_allclose(s.mag["field_B"][0], [30.0, 0.0, -30.0])
        np.testing.assert_array_equal(s.vo["p_VC"][:, 0], np.arange(4.0))

    def test_gyro_in_degrees_is_error(self):
        sc = _sc()
        sc.data["gyro_rad[0]"] = np.full(50, 90.0)
        with pytest.raises(InputError, match="implausible for rad/s"):
            ulog_streams([sc], "x.ulg")

    def test_missing_field_named(self):
        sc = _sc()
        del sc.data["gyro_rad[1]"]
        with pytest.raises(InputError, match=r"sensor_combined: missing field\(s\) gyro_rad\[1\]"):
            ulog_streams([sc], "x.ulg")
