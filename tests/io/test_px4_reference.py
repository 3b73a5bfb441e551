"""PX4's estimate and GPS from a ULog written by the test helper: frames, validity, counts, refusals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from io_ulog_writer import ALT, LAT, LON, PITCH, ROLL, T0_US, YAW, px4_topics, reference_topics, write_ulog
from uavpose.errors import InputError
from uavpose.geometry import quat_to_rot
from uavpose.io.px4_reference import WGS84_A_M, WGS84_E2, read_gps_site, read_px4_reference

@pytest.fixture
def ulog(tmp_path):
    topics, _, _ = px4_topics()
    path = tmp_path / "ref.ulg"
    write_ulog(path, {**topics, **reference_topics()}, params={"EKF2_MAG_DECL": -3.5, "EKF2_DECL_TYPE": 7.0})
    return path


class TestAttitude:
    def test_body_axes_in_enu(self, ulog):
        ref = read_px4_reference(ulog)
        R_WB = quat_to_rot(ref.attitude.q_wxyz[0])
        forward = [np.sin(YAW) * np.cos(PITCH), np.cos(YAW) * np.cos(PITCH), np.sin(PITCH)]  # nose up: +z in ENU
        np.testing.assert_allclose(R_WB[:, 0], forward, atol=1e-6)
        R_ned_frd = Rotation.from_euler("ZYX", [YAW, PITCH, ROLL]).as_matrix()
        down_enu = np.array([R_ned_frd[1, 2], R_ned_frd[0, 2], -R_ned_frd[2, 2]])  # FRD z in ENU
        np.testing.assert_allclose(R_WB[:, 2], -down_enu, atol=1e-6)  # FLU z is up: minus FRD's down

    def test_stamps_are_timestamp_sample_seconds_since_boot(self, ulog):
        ref = read_px4_reference(ulog)
        t = ref.attitude.t_ns()
        assert t[0] == T0_US * 1000 and t[1] - t[0] == 50_000_000 and len(ref.attitude) == 50
        assert ref.reports["vehicle_attitude"]["used"] == 50

    def test_non_unit_quaternion_is_malformed(self, tmp_path):
        topics = reference_topics(n_att=200)
        fields, rows = topics["vehicle_attitude"]
        rows[5] = (rows[5][0], rows[5][1], np.array([0.5, 0.0, 0.0, 0.0]))
        write_ulog(tmp_path / "b.ulg", {"vehicle_attitude": (fields, rows)})
        ref = read_px4_reference(tmp_path / "b.ulg")
        rep = ref.reports["vehicle_attitude"]
        assert rep["malformed"] == 1 and rep["used"] == 199 and rep["rows"] == 200


class TestPositions:
    def test_local_position_ned_to_enu_valid_rows_only(self, ulog):
        ref = read_px4_reference(ulog)
        assert len(ref.pose) == 7 and ref.reports["vehicle_local_position"]["not_valid"] == 3
        np.testing.assert_allclose(ref.pose.p[0], [2.0, 4.0, -3.0])  # NED (4, 2, 3) -> ENU (2, 4, -3)
        np.testing.assert_allclose(np.abs(ref.pose.q_wxyz @ ref.attitude.q_wxyz[0]), 1.0, atol=1e-6)  # slerped

    def test_gps_enu_about_first_3d_fix(self, ulog):
        ref = read_px4_reference(ulog)
        assert ref.reports["gps"]["no_3d_fix"] == 1 and len(ref.gps) == 3
        fix = ref.first_fix
        assert fix.lat_deg == pytest.approx(LAT) and fix.alt_m == pytest.approx(ALT) and fix.utc_s == pytest.approx(1_618_986_658.2)
        s2 = np.sin(np.radians(LAT)) ** 2
        north_per_deg = np.radians(1.0) * WGS84_A_M * (1 - WGS84_E2) / (1 - WGS84_E2 * s2) ** 1.5  # meridian radius
        east_per_deg = np.radians(1.0) * WGS84_A_M / np.sqrt(1 - WGS84_E2 * s2) * np.cos(np.radians(LAT))
        np.testing.assert_allclose(ref.gps.p[0], 0.0, atol=1e-9)
        np.testing.assert_allclose(ref.gps.p[1], [0.0, 1e-4 * north_per_deg, 0.0], atol=2e-3)
        np.testing.assert_allclose(ref.gps.p[2], [1e-4 * east_per_deg, 0.0, 10.0], atol=2e-3)
        np.testing.assert_array_equal(ref.gps.q_wxyz, np.tile([1.0, 0, 0, 0], (3, 1)))

    def test_gps_site_and_parameters(self, ulog):
        fix, params = read_gps_site(ulog)
        assert fix.lon_deg == pytest.approx(LON) and params == {"EKF2_MAG_DECL": -3.5, "EKF2_DECL_TYPE": 7.0}


def test_log_without_attitude_refused_naming_log_and_topics(tmp_path):
    topics, _, _ = px4_topics()
    write_ulog(tmp_path / "imu.ulg", topics)
    with pytest.raises(InputError, match=r"imu\.ulg: missing topic\(s\) vehicle_attitude, vehicle_local_position, "
                                         r"vehicle_gps_position or sensor_gps"):
        read_px4_reference(tmp_path / "imu.ulg")


def test_optional_topics_absent_are_none(tmp_path):
    write_ulog(tmp_path / "att.ulg", {"vehicle_attitude": reference_topics()["vehicle_attitude"]})
    ref = read_px4_reference(tmp_path / "att.ulg")
    assert ref.pose is None and ref.gps is None and ref.first_fix is None and len(ref.attitude) == 50
