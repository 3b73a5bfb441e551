"""Analytic test motions and the multirotor flight: exact derivatives, exact IMU (DESIGN.md 4, 12)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uavpose.geometry import quats_to_rots_scipy, rots_to_quats_scipy, so3_log
from uavpose.sim.config import TrajectoryConfig
from uavpose.sim.flight import flight_kinematics, profile, smoothstep
from uavpose.sim.scenarios import default_config
from uavpose.sim.trajectory import circle, coning, constant_rate

from ._integrate import integrate_imu

G = 9.81


def _numeric_rate(rot_at, t: float, h: float = 1e-4) -> np.ndarray:
    """Body rate by a Richardson-extrapolated central difference of R(t) (O(h^4))."""

    def central(step: float) -> np.ndarray:
        return so3_log(rot_at(t - step).T @ rot_at(t + step)) / (2.0 * step)

    return (4.0 * central(h) - central(2.0 * h)) / 3.0


class TestAnalyticMotions:
    @pytest.mark.parametrize("make", [constant_rate, coning, circle])
    def test_integrated_imu_reproduces_truth(self, make):
        d = make()
        tr = d.truth
        R_true = quats_to_rots_scipy(tr.q_WB)
        R, v, p = integrate_imu(d.imu.t_s, d.imu.gyro_rad_s, d.imu.acc_m_s2, R_true[0], tr.v_WB[0], tr.p_WB[0], G)
        att = np.linalg.norm(Rotation.from_matrix(np.einsum("nji,njk->nik", R_true, R)).as_rotvec(), axis=1)
        # coning at 2*pi rad/s is the hard case for a 2-sample algorithm at 200 Hz (error ~1e-4 rad)
        assert att.max() < 1e-4
        assert np.abs(v - tr.v_WB).max() < 2e-3
        assert np.abs(p - tr.p_WB).max() < 1e-2

    def test_coning_rate_is_the_derivative_of_attitude(self):
        d = coning(half_angle_rad=0.2, cone_rate_rad_s=3.0)
        b, w = 0.2, 3.0

        def rot(t):
            q = np.array([[np.cos(b / 2), np.sin(b / 2) * np.cos(w * t), np.sin(b / 2) * np.sin(w * t), 0.0]])
            return quats_to_rots_scipy(q)[0]

        for k in (0, 57, 1234):
            np.testing.assert_allclose(d.imu.gyro_rad_s[k], _numeric_rate(rot, d.imu.t_s[k]), atol=1e-8)

    def test_circle_specific_force(self):
        d = circle(radius_m=2.0, speed_m_s=1.0)
        # centripetal 0.5 m/s^2 toward the centre = body +y (left) for a CCW circle, gravity on z
        np.testing.assert_allclose(d.imu.acc_m_s2[:, 1], 0.5, atol=1e-12)
        np.testing.assert_allclose(d.imu.acc_m_s2[:, 2], G, atol=1e-12)
        np.testing.assert_allclose(d.imu.gyro_rad_s[:, 2], 0.5, atol=1e-15)

    def test_quaternion_round_trip_and_sign(self):
        q = rots_to_quats_scipy(Rotation.random(50, random_state=3).as_matrix())
        assert (q[:, 0] >= 0).all()
        np.testing.assert_allclose(rots_to_quats_scipy(quats_to_rots_scipy(q)), q, atol=1e-12)


class TestProfiles:
    def test_smoothstep_ends(self):
        s, d1, d2 = smoothstep(np.array([0.0, 0.5, 1.0]))
        np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
        np.testing.assert_allclose(d1[[0, 2]], 0.0)
        np.testing.assert_allclose(d2, 0.0, atol=1e-12)

    def test_derivatives_match_finite_differences(self):
        knots = ((0.0, 1.0), (2.0, 3.0), (3.0, -1.0))
        t = np.linspace(-0.5, 3.5, 401)
        h = 1e-5
        v, d1, d2 = profile(knots, t, "k")
        vp, d1p, _ = profile(knots, t + h, "k")
        vm, d1m, _ = profile(knots, t - h, "k")
        np.testing.assert_allclose(d1, (vp - vm) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(d2, (d1p - d1m) / (2 * h), atol=1e-4)


class TestFlight:
    cfg = default_config("paper-outdoor").trajectory

    def test_rate_and_velocity_are_exact_derivatives(self):
        for t in (6.3, 14.0, 20.7, 35.1, 55.0, 71.33, 98.9):

            def rot(s):
                return flight_kinematics(self.cfg, np.array([s]), G).R_WB[0]

            kin = flight_kinematics(self.cfg, np.array([t]), G)
            np.testing.assert_allclose(kin.omega_B[0], _numeric_rate(rot, t), atol=1e-8)
            h = 1e-4
            kp = flight_kinematics(self.cfg, np.array([t - h, t + h]), G)
            np.testing.assert_allclose(kin.a_W[0], (kp.v_W[1] - kp.v_W[0]) / (2 * h), atol=1e-6)
            np.testing.assert_allclose(kin.v_W[0], (kp.p_W[1] - kp.p_W[0]) / (2 * h), atol=1e-6)

    def test_acceleration_and_rate_continuous_at_every_knot(self):
        knots = {k[0] for ks in (self.cfg.speed_knots, self.cfg.yaw_knots_deg, self.cfg.climb_knots) for k in ks}
        eps = 1e-7
        for tk in sorted(knots):
            kin = flight_kinematics(self.cfg, np.array([tk - eps, tk + eps]) if tk > 0 else np.array([0.0, eps]), G)
            assert np.abs(np.diff(kin.a_W, axis=0)).max() < 1e-5, tk
            assert np.abs(np.diff(kin.omega_B, axis=0)).max() < 1e-5, tk

    def test_thrust_along_body_z_and_heading_follows_yaw(self):
        t = np.arange(0, 26000) / 200.0
        kin = flight_kinematics(self.cfg, t, G)
        thrust = kin.a_W + [0.0, 0.0, G]
        thrust /= np.linalg.norm(thrust, axis=1)[:, None]
        np.testing.assert_allclose(kin.R_WB[:, :, 2], thrust, atol=1e-12)
        moving = np.linalg.norm(kin.v_W[:, :2], axis=1) > 0.5
        course = np.arctan2(kin.v_W[moving, 1], kin.v_W[moving, 0])
        body_x = kin.R_WB[moving, :, 0]
        heading = np.arctan2(body_x[:, 1], body_x[:, 0])
        assert np.abs(np.angle(np.exp(1j * (course - heading)))).max() < np.radians(0.5)

    def test_noise_free_imu_integrates_to_truth_over_the_flight(self):
        from uavpose.sim.scenarios import simulate

        d = simulate("paper-outdoor", 0, noise_free=True)
        tr = d.truth
        R_true = quats_to_rots_scipy(tr.q_WB)
        R, v, p = integrate_imu(d.imu.t_s, d.imu.gyro_rad_s, d.imu.acc_m_s2, R_true[0], tr.v_WB[0], tr.p_WB[0], G)
        att = np.linalg.norm(Rotation.from_matrix(np.einsum("nji,njk->nik", R_true, R)).as_rotvec(), axis=1)
        assert att.max() < 1e-5  # rad, over 130 s
        assert np.abs(v - tr.v_WB).max() < 1e-4  # m/s
        assert np.abs(p - tr.p_WB).max() < 5e-3  # m

    def test_single_knot_profile_is_static(self):
        kin = flight_kinematics(TrajectoryConfig(), np.arange(0, 201) / 200.0, G)
        assert np.abs(kin.v_W).max() == 0.0 and np.abs(kin.omega_B).max() == 0.0
