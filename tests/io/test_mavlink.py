"""MAVLink's frames against the project's (the one place, io/mavlink_frames.py), the messages
uavpose reads and writes, and the link checks (bad CRC, another system, MAVLink 1, duplicates,
losses and reordering)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uavpose.geometry import quat_to_rot
from uavpose.io import mavlink as M
from uavpose.io.mavlink_frames import from_upper_triangle, pose_covariance_ned_frd, upper_triangle
from uavpose.io.px4_frames import attitude_ned_frd_enu_flu, body_frd_flu, world_ned_enu
from uavpose.io.mavlink_link import LinkCounts, LinkFilter, SeqTracker, check_url
from uavpose.errors import InputError

RNG = np.random.default_rng(17)
M_NED_ENU = np.array([[0, 1, 0], [1, 0, 0], [0, 0, -1.0]])
M_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def _quat(n=None):
    q = Rotation.random(n, random_state=3).as_quat()  # x y z w
    return np.roll(q, 1, axis=-1)


def _mav(system=1, component=1):
    return M.mavlink_module().MAVLink(None, srcSystem=system, srcComponent=component)


def _parse(bufs):
    parser = M.mavlink_module().MAVLink(None)
    parser.robust_parsing = True
    out = []
    for b in bufs:
        out += parser.parse_buffer(bytes(b)) or []
    return out


class TestFrames:
    def test_vectors_are_the_permutations_of_the_axes(self):
        v = RNG.standard_normal((5, 3))
        assert np.allclose(world_ned_enu(v), v @ M_NED_ENU.T)
        assert np.allclose(body_frd_flu(v), v @ M_FRD_FLU.T)
        assert np.allclose(world_ned_enu(world_ned_enu(v)), v) and np.allclose(body_frd_flu(body_frd_flu(v)), v)

    @pytest.mark.parametrize("batch", [False, True])
    def test_attitude_is_R_NED_FRD_of_the_rotation_matrices(self, batch):
        q_WB = _quat(6) if batch else _quat()
        q = attitude_ned_frd_enu_flu(q_WB)
        for qi, qw in zip(np.atleast_2d(q), np.atleast_2d(q_WB)):
            assert np.allclose(quat_to_rot(qi), M_NED_ENU @ quat_to_rot(qw) @ M_FRD_FLU, atol=1e-12)
            assert qi[0] >= 0
        back = attitude_ned_frd_enu_flu(q)
        assert np.allclose(np.abs(np.sum(np.atleast_2d(back) * np.atleast_2d(q_WB), axis=-1)), 1.0)

    def test_a_level_body_facing_north_is_yaw_zero_in_ned(self):
        # ENU: facing north = body x along +y: yaw +90 deg about up. In NED that is yaw 0.
        q_WB = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
        rpy = Rotation.from_quat(np.roll(attitude_ned_frd_enu_flu(q_WB), -1)).as_euler("ZYX")
        assert np.allclose(rpy, 0.0, atol=1e-12)

    def test_covariance_maps_with_the_same_matrices_both_ways(self):
        A = RNG.standard_normal((6, 6))
        C = A @ A.T
        T = np.zeros((6, 6))
        T[:3, :3], T[3:, 3:] = M_NED_ENU, M_FRD_FLU
        assert np.allclose(pose_covariance_ned_frd(C), T @ C @ T.T)
        assert np.allclose(pose_covariance_ned_frd(pose_covariance_ned_frd(C)), C)
        assert np.allclose(from_upper_triangle(upper_triangle(C)), C) and len(upper_triangle(C)) == 21
        assert upper_triangle(np.diag(np.arange(1.0, 7.0)))[[0, 6, 11, 15, 18, 20]].tolist() == [1, 2, 3, 4, 5, 6]


class TestMessages:
    def _pose(self):
        A = RNG.standard_normal((6, 6))
        return M.PoseOut(12.345678, np.array([1.0, 2.0, 3.0]), _quat(), np.array([0.5, -0.2, 0.1]),
                         np.array([0.01, 0.02, -0.03]), A @ A.T + np.eye(6), np.diag([0.1, 0.2, 0.3]), 7)

    def test_odometry_round_trips_to_the_filter_frames(self):
        pose = self._pose()
        msg = _parse([M.odometry_message(_mav(), pose, M.usec(pose.t_s)).pack(_mav())])[0]
        assert msg.get_type() == "ODOMETRY" and msg.frame_id == 20 and msg.child_frame_id == 12
        assert msg.reset_counter == 7 and msg.estimator_type == 8
        t, p, q, P = M.pose_from_odometry(msg)
        assert t == pytest.approx(pose.t_s, abs=1e-6)
        assert np.allclose(p, pose.p_WB, atol=1e-6)
        assert abs(abs(np.dot(q, pose.q_WB)) - 1) < 1e-6
        assert np.allclose(P, pose.P_pose, rtol=1e-5, atol=1e-6)
        assert np.allclose([msg.x, msg.y, msg.z], [2.0, 1.0, -3.0], atol=1e-6)  # NED of ENU (1, 2, 3)
        R = quat_to_rot(pose.q_WB)
        assert np.allclose([msg.vx, msg.vy, msg.vz], body_frd_flu(R.T @ pose.v_WB), atol=1e-6)
        assert np.allclose([msg.rollspeed, msg.pitchspeed, msg.yawspeed], body_frd_flu(pose.omega_B), atol=1e-6)

    def test_vision_position_estimate(self):
        pose = self._pose()
        msg = _parse([M.vision_position_message(_mav(), pose, 5).pack(_mav())])[0]
        R = Rotation.from_euler("ZYX", [msg.yaw, msg.pitch, msg.roll]).as_matrix()
        assert np.allclose(R, M_NED_ENU @ quat_to_rot(pose.q_WB) @ M_FRD_FLU, atol=1e-6)
        assert msg.reset_counter == 7 and msg.covariance[0] == pytest.approx(pose_covariance_ned_frd(pose.P_pose)[0, 0], rel=1e-6)

    def test_highres_imu_carries_the_imu_and_the_field_in_flu(self):
        mav = _mav()
        m = _parse([M.highres_imu_message(mav, 2.5, [0.1, 0.2, 0.3], [1.0, 2.0, 9.8], [20.0, 5.0, -40.0]).pack(mav)])[0]
        imu, mag = M.decode(m)
        assert imu.kind == "imu" and imu.t_s == 2.5 and np.allclose(imu.a, [0.1, 0.2, 0.3]) and np.allclose(imu.b, [1, 2, 9.8])
        assert mag.kind == "mag" and np.allclose(mag.a, [20.0, 5.0, -40.0], atol=1e-4)
        assert np.allclose([m.xacc, m.yacc, m.zacc], [1.0, -2.0, -9.8], atol=1e-6)  # FRD on the wire
        only_mag = _parse([M.highres_imu_message(mav, 2.6, field_B_uT=[1.0, 2.0, 3.0]).pack(mav)])[0]
        assert [s.kind for s in M.decode(only_mag)] == ["mag"]

    def test_scaled_and_raw_imu_scaling(self):
        mav = _mav()
        scaled = mav.scaled_imu_encode(1500, 0, 0, -1000, 100, -200, 300, 500, 0, 0)  # -1 g on FRD z = +1 g up
        for m in _parse([scaled.pack(mav), mav.raw_imu_encode(1_500_000, 0, 0, -1000, 100, -200, 300, 500, 0, 0).pack(mav)]):
            imu, mag = M.decode(m)
            assert imu.t_s == pytest.approx(1.5)
            assert np.allclose(imu.b, [0, 0, 9.80665]) and np.allclose(imu.a, [0.1, 0.2, -0.3])
            assert np.allclose(mag.a, [50.0, 0.0, 0.0])  # 500 mgauss = 50 uT

    def test_distance_sensor_in_centimetres_and_only_facing_down(self):
        mav = _mav()
        down = _parse([M.distance_sensor_message(mav, 3.05, 1.234, 0.2, 6.0).pack(mav)])[0]
        (s,) = M.decode(down)
        assert s.kind == "range" and s.t_s == pytest.approx(3.05) and s.a[0] == pytest.approx(1.23)
        unknown = _parse([M.distance_sensor_message(mav, 3.1, math.nan, 0.2, 6.0).pack(mav)])[0]
        assert math.isnan(M.decode(unknown)[0].a[0])
        forward = _parse([mav.distance_sensor_encode(100, 20, 600, 150, 1, 0, 0, 255).pack(mav)])[0]
        assert M.decode(forward) == []

    def test_attitude_is_a_reference_in_the_project_frames(self):
        mav = _mav()
        q = _quat()
        (s,) = M.decode(_parse([M.attitude_message(mav, 1.0, q).pack(mav)])[0])
        assert s.kind == "attitude" and abs(abs(np.dot(s.a, q)) - 1) < 1e-6

    def test_vo_odometry_is_the_camera_pose_as_given(self):
        mav = _mav(1, M.COMP_ID_VIO)
        q = _quat()
        (s,) = M.decode(_parse([M.vo_odometry_message(mav, 7.04, np.array([0.1, -0.2, 0.3]), q, 3).pack(mav)])[0])
        assert s.kind == "vo" and s.t_s == pytest.approx(7.04) and s.segment == 3
        assert np.allclose(s.a, [0.1, -0.2, 0.3], atol=1e-7) and np.allclose(s.b, q, atol=1e-6)


class TestLink:
    def _imu(self, mav, t):
        return bytes(M.highres_imu_message(mav, t, [0, 0, 0], [0, 0, 9.81]).pack(mav))

    def _stream(self, n, system=1):
        mav = _mav(system)
        out = []
        for k in range(n):
            out.append(self._imu(mav, 0.005 * k))
            mav.seq = (mav.seq + 1) % 256
        return out

    def test_bad_crc_another_system_mavlink1_and_duplicates_are_counted_and_ignored(self):
        good = self._stream(10)
        bad = bytearray(good[3])
        bad[12] ^= 0xFF  # a payload byte: the CRC no longer fits
        v1 = M.mavlink_module()  # a MAVLink 1 frame of a heartbeat
        mav1 = v1.MAVLink(None, srcSystem=1, srcComponent=1)
        mav1.WIRE_PROTOCOL_VERSION = "1.0"
        frame1 = bytes(mav1.heartbeat_encode(2, 12, 0, 0, 4).pack(mav1, force_mavlink1=True))
        foreign = self._stream(2, system=42)
        order = good[:3] + [bytes(bad)] + good[4:6] + [frame1] + foreign + [good[5], good[5]] + good[6:]
        f = LinkFilter(system=1)
        taken = [m for m in _parse(order) if f.accept(m)]
        c = f.counts
        assert (c.bad_crc, c.wrong_version, c.other_system, c.duplicate) == (1, 1, 2, 2)
        assert [round(m.time_usec / 5000) for m in taken] == [0, 1, 2, 4, 5, 6, 7, 8, 9]
        assert c.lost == 1  # the one with the bad CRC never came

    def test_losses_and_reordering_from_the_sequence_numbers(self):
        rng = np.random.default_rng(5)
        seqs = [k % 256 for k in range(2000)]
        kept = [s for s in seqs if rng.random() > 0.05]
        for i in range(0, len(kept) - 3, 17):  # swap neighbours: reordered, not lost
            kept[i], kept[i + 2] = kept[i + 2], kept[i]
        c, t = LinkCounts(), SeqTracker()
        for s in kept + [2000 % 256]:  # a last packet shows the losses at the end
            t.see(s, c)
        assert c.lost == len(seqs) + 1 - len(kept) - 1
        assert c.reordered > 100 and c.duplicate == 0

    @pytest.mark.parametrize("url", ["udpin:0.0.0.0:14540", "udpout:127.0.0.1:14550", "tcp:localhost:5760",
                                     "/dev/ttyACM0,921600", "/dev/ttyUSB0"])
    def test_urls_pymavlink_takes(self, url):
        assert check_url(url, "--mavlink") == url

    @pytest.mark.parametrize("url", ["", "x", "udpin:0.0.0.0", "udpin:host:0", "udpin:host:70000", "tcp::5760",
                                     "/dev/ttyACM0,fast", "udpin:h:1e3"])
    def test_urls_refused_with_one_line(self, url):
        with pytest.raises(InputError, match="--mavlink"):
            check_url(url, "--mavlink")
