"""VO emulator: frame V, scale, latency, error sizes against the paper's ORB-SLAM row (DESIGN.md 12)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uavpose.errors import ConfigError
from uavpose.geometry import pose_inv, quats_to_rots_scipy
from uavpose.sim.config import TRACK_LENGTH_M, VoSimConfig, noise_free
from uavpose.sim.scenarios import default_config, simulate
from uavpose.sim.trajectory import Kinematics
from uavpose.sim.vo_emulator import along_track_markov, slow_error_ms_W, slow_error_over_path, vo_alone_rmse, vo_body_poses_W

PAPER_ORB_SLAM = {"x_m": 0.473, "y_m": 1.167, "roll_deg": 2.943, "pitch_deg": 3.799, "yaw_deg": 3.384}


def _true_T_VC(d):
    idx = np.searchsorted(d.truth.t_s, d.vo.t_s)
    R_WB = quats_to_rots_scipy(d.truth.q_WB[idx])
    T_BC = d.calib.T_BC
    R_WC = R_WB @ T_BC[:3, :3]
    p_WC = d.truth.p_WB[idx] + R_WB @ T_BC[:3, 3]
    T_VW = pose_inv(np.asarray(d.meta["T_WV_truth"]))
    return T_VW[:3, :3] @ R_WC, p_WC @ T_VW[:3, :3].T + T_VW[:3, 3]


def _only(cfg, **vo):
    clean = noise_free(cfg)
    return dataclasses.replace(clean, vo=dataclasses.replace(clean.vo, **vo))


class TestNoiseFree:
    def test_poses_are_the_true_camera_in_V_over_lambda(self, paper0_clean):
        d = paper0_clean
        R_VC, p_VC_m = _true_T_VC(d)
        np.testing.assert_allclose(quats_to_rots_scipy(d.vo.q_VC), R_VC, atol=1e-12)
        np.testing.assert_allclose(d.vo.p_VC, p_VC_m / 18.265, atol=1e-12)
        np.testing.assert_allclose(d.vo.p_VC[0], 0.0, atol=1e-15)
        np.testing.assert_allclose(quats_to_rots_scipy(d.vo.q_VC[:1])[0], np.eye(3), atol=1e-12)
        assert (d.vo.segment == 0).all()

    def test_vo_alone_error_is_zero(self, paper0_clean):
        r = vo_alone_rmse(paper0_clean)
        assert max(r.values()) < 1e-9

    def test_T_WV_is_the_camera_at_the_first_frame(self, paper0_clean):
        d = paper0_clean
        R_WB, p_WB = vo_body_poses_W(d)
        k = np.searchsorted(d.truth.t_s, d.vo.t_s[0])
        np.testing.assert_allclose(p_WB[0], d.truth.p_WB[k], atol=1e-12)


class TestErrorModel:
    cfg = default_config("paper-outdoor")

    def test_white_position_noise_is_in_C_and_largest_along_the_optical_axis(self):
        d = simulate("paper-outdoor", 2, _only(self.cfg, pos_white_C_m=self.cfg.vo.pos_white_C_m))
        R_VC, p_VC_m = _true_T_VC(d)
        err_C = np.einsum("nji,nj->ni", R_VC, d.vo.p_VC * 18.265 - p_VC_m)
        np.testing.assert_allclose(err_C.std(axis=0), self.cfg.vo.pos_white_C_m, rtol=0.05)
        assert err_C.std(axis=0)[2] > 2.0 * err_C.std(axis=0)[0]
        # attitude untouched: position error is not coupled to attitude error
        np.testing.assert_allclose(quats_to_rots_scipy(d.vo.q_VC), R_VC, atol=1e-12)

    def test_attitude_noise_leaves_position_exact(self):
        d = simulate("paper-outdoor", 2, _only(self.cfg, att_white_C_deg=(3.0, 3.0, 3.0), att_drift_C_deg_sqrt_s=(0.2, 0.2, 0.2)))
        _, p_VC_m = _true_T_VC(d)
        np.testing.assert_allclose(d.vo.p_VC * 18.265, p_VC_m, atol=1e-9)
        r = vo_alone_rmse(d)
        assert r["x_m"] < 0.01 and r["yaw_deg"] > 1.0  # lever arm only

    def test_scale_drift_acts_on_increments(self):
        d = simulate("paper-outdoor", 4, _only(self.cfg, log_scale_drift_sqrt_s=0.002))
        _, p_VC_m = _true_T_VC(d)
        ratio = np.linalg.norm(d.vo.p_VC * 18.265, axis=1)[1:] / np.linalg.norm(p_VC_m, axis=1)[1:]
        assert abs(ratio[:25] - 1.0).max() < 0.01  # close to 1 at the start
        assert abs(ratio[-1] - 1.0) > 1e-4

    def test_slow_error_has_its_configured_level_in_every_flight(self):
        sizes = self.cfg.vo.pos_slow_C_m
        for seed in (0, 3):
            d = simulate("paper-outdoor", seed, _only(self.cfg, pos_slow_C_m=sizes))
            R_VC, p_VC_m = _true_T_VC(d)
            err_C = np.einsum("nji,nj->ni", R_VC, d.vo.p_VC * 18.265 - p_VC_m)
            np.testing.assert_allclose(np.sqrt(np.mean(err_C**2, axis=0)), sizes, rtol=1e-6)

    def test_free_draws_option_gives_other_levels(self):
        vo = dataclasses.replace(self.cfg.vo, per_flight_rms=False)
        cfg = _only(self.cfg, pos_slow_C_m=vo.pos_slow_C_m, per_flight_rms=False)
        d = simulate("paper-outdoor", 0, cfg)
        R_VC, p_VC_m = _true_T_VC(d)
        err_C = np.einsum("nji,nj->ni", R_VC, d.vo.p_VC * 18.265 - p_VC_m)
        assert abs(np.sqrt(np.mean(err_C[:, 2] ** 2)) / vo.pos_slow_C_m[2] - 1.0) > 0.01

    def test_slow_error_moves_with_distance_not_time(self):
        rng = np.random.default_rng(1)
        t = np.linspace(0.0, 10.0, 251)
        x = np.where(t < 5.0, 0.0, t - 5.0)  # 5 s hovering, then 5 m along x
        p = np.column_stack([x, np.zeros_like(t), np.zeros_like(t)])
        e = slow_error_over_path(p, np.array([1.0, 1.0, 1.0]), 30.0, rng)
        hover = t < 5.0
        np.testing.assert_array_equal(e[hover], 0.0)  # no travel, no drift
        assert np.abs(e[~hover]).max() > 1e-3
        # the same path flown twice as fast gives the same error at the same distance
        t2 = np.linspace(0.0, 10.0, 251)
        p2 = np.column_stack([np.where(t2 < 5.0, 0.0, np.minimum(2.0 * (t2 - 5.0), 5.0)), 0 * t2, 0 * t2])
        e2 = slow_error_over_path(p2, np.array([1.0, 1.0, 1.0]), 30.0, np.random.default_rng(1))
        np.testing.assert_allclose(e2[-1], e[-1], atol=1e-9)

    def test_latency(self, paper0):
        np.testing.assert_allclose(paper0.vo.t_arrival_s, paper0.vo.t_s + self.cfg.vo.latency_s)

    def test_start_at_zero_option(self):
        cfg = dataclasses.replace(self.cfg, vo=dataclasses.replace(self.cfg.vo, start="zero"))
        d = simulate("paper-outdoor", 0, cfg)
        assert d.vo.t_s[0] == 0.0 and d.meta["vo_start_s"] == 0.0


def test_vo_alone_rmse_of_seed_0_is_close_to_the_papers_orb_slam_row():
    """The paper's row is one flight: a single simulated flight reproduces it, not only a mean."""
    r = vo_alone_rmse(simulate("paper-outdoor", 0))
    for key, paper in PAPER_ORB_SLAM.items():
        assert r[key] == pytest.approx(paper, rel=0.25), (key, r[key], paper)


@pytest.mark.slow
def test_vo_alone_rmse_matches_the_papers_orb_slam_row_over_10_seeds():
    rows = [vo_alone_rmse(simulate("paper-outdoor", s)) for s in range(10)]
    for key, paper in PAPER_ORB_SLAM.items():
        mean = float(np.mean([r[key] for r in rows]))
        assert mean == pytest.approx(paper, rel=0.25), (key, mean, paper)
    assert np.mean([r["x_m"] for r in rows]) < np.mean([r["y_m"] for r in rows])


def test_takeoff_height_changes_keep_the_scale_observable():
    """VO height changes over the take-off's 0.5 s pairs follow the truth: a least-squares scale
    from them is within 3 % (white jitter of the table's size would bias it far low)."""
    for seed in range(5):
        d = simulate("paper-outdoor", seed)
        t0, t1 = d.meta["phases"]["takeoff"]
        T_WV = np.asarray(d.meta["T_WV_truth"])
        z_vo = (d.vo.p_VC @ T_WV[:3, :3].T)[:, 2]  # VO units, vertical in W
        _, p_VC_m = _true_T_VC(d)
        z_true = (p_VC_m @ T_WV[:3, :3].T)[:, 2]
        a = np.searchsorted(d.vo.t_s, np.arange(t0, t1 - 0.25, 0.5) - 1e-9)
        b = a + 12  # 0.5 s at 25 Hz
        dz, dh = z_vo[b] - z_vo[a], z_true[b] - z_true[a]
        lam = float(dz @ dh / (dz @ dz))
        assert lam == pytest.approx(18.265, rel=0.03), (seed, lam)


class TestMapFrame:
    """slow_error_frame "map": the slow error builds up in V and stays there when the camera turns."""

    cfg = default_config("paper-outdoor")

    def test_error_made_stays_in_the_map_and_new_error_follows_the_camera(self):
        n = 401
        x = np.concatenate([np.linspace(0.0, 60.0, 201), np.full(200, 60.0)])  # 60 m, then a turn on the spot
        p = np.column_stack([x, np.zeros(n), np.zeros(n)])
        turned = Rotation.from_rotvec([0.0, np.pi / 2, 0.0]).as_matrix()  # z_C -> x_V
        R_VC = np.stack([np.eye(3)] * 201 + [turned] * 200)
        e = slow_error_over_path(p, np.array([0.0, 0.0, 1.0]), 30.0, np.random.default_rng(3), R_VC)
        np.testing.assert_array_equal(e[:201, :2], 0.0)  # driven along z_C = z_V before the turn
        assert np.abs(e[:201, 2]).max() > 0.1
        np.testing.assert_allclose(e[201:], np.broadcast_to(e[200], (200, 3)), atol=1e-12)  # no travel: the map's error holds
        p2 = np.column_stack([np.linspace(0.0, 60.0, n), np.zeros(n), np.zeros(n)])
        e2 = slow_error_over_path(p2, np.array([0.0, 0.0, 1.0]), 30.0, np.random.default_rng(3), np.stack([turned] * n))
        np.testing.assert_allclose(e2[:, 1:], 0.0, atol=1e-15)  # the camera turned first: along x_V only
        assert np.abs(e2[:, 0]).max() > 0.1

    def test_a_typical_flight_has_the_expected_level_per_axis_of_W(self):
        vo = dataclasses.replace(self.cfg.vo, slow_error_frame="map")
        for seed in (0, 3):
            d = simulate("paper-outdoor", seed, _only(self.cfg, slow_error_frame="map", pos_slow_map_C_m=vo.pos_slow_map_C_m))
            R_VC, p_VC_m = _true_T_VC(d)
            R_WV = np.asarray(d.meta["T_WV_truth"])[:3, :3]
            err_W = (d.vo.p_VC * 18.265 - p_VC_m) @ R_WV.T
            want = np.sqrt(slow_error_ms_W(p_VC_m, R_VC, R_WV, np.asarray(vo.pos_slow_map_C_m), vo.pos_slow_length_m))
            got = np.sqrt(np.mean(err_W**2, axis=0))
            assert np.all(np.abs(got / want - 1.0) <= vo.typical_tolerance + 1e-9), (seed, got, want)

    def test_expected_level_matches_free_draws(self):
        """slow_error_ms_W is the mean square of the process it describes (200 free draws)."""
        d = simulate("paper-outdoor", 0, noise_free(self.cfg))
        R_VC, p_VC_m = _true_T_VC(d)
        R_WV = np.asarray(d.meta["T_WV_truth"])[:3, :3]
        sigma = np.array([0.5, 0.2, 1.0])
        ms = np.mean([np.mean((slow_error_over_path(p_VC_m, sigma, 30.0, np.random.default_rng(k), R_VC) @ R_WV.T) ** 2, axis=0)
                      for k in range(200)], axis=0)
        np.testing.assert_allclose(ms, slow_error_ms_W(p_VC_m, R_VC, R_WV, sigma, 30.0), rtol=0.15)

    @pytest.mark.slow
    def test_vo_alone_matches_the_papers_row_over_10_seeds(self):
        """As the map demo simulates it: the smooth along-track error too."""
        cfg = dataclasses.replace(self.cfg, vo=dataclasses.replace(self.cfg.vo, slow_error_frame="map",
                                                                   pos_track_length_m=TRACK_LENGTH_M))
        rows = [vo_alone_rmse(simulate("paper-outdoor", s, cfg)) for s in range(10)]
        for key, paper in PAPER_ORB_SLAM.items():
            assert float(np.mean([r[key] for r in rows])) == pytest.approx(paper, rel=0.25), key

    def test_unknown_frame_is_a_config_error(self):
        cfg = dataclasses.replace(self.cfg, vo=dataclasses.replace(self.cfg.vo, slow_error_frame="body"))
        with pytest.raises(ConfigError, match="slow_error_frame"):
            simulate("paper-outdoor", 0, cfg)


def _path_kinematics(p_W: np.ndarray, dt_s: float) -> Kinematics:
    n = len(p_W)
    v_W = np.gradient(p_W, dt_s, axis=0)
    zeros = np.zeros((n, 3))
    return Kinematics(np.arange(n) * dt_s, p_W, v_W, zeros, np.stack([np.eye(3)] * n), zeros)


class TestSmoothAlongTrack:
    """pos_track_length_m > 0: the along-track error is a second-order Gauss-Markov process in
    the horizontal distance, driven along the direction of travel, smooth from frame to frame."""

    vo = VoSimConfig(pos_track_white_m=0.78, pos_track_length_m=TRACK_LENGTH_M)

    def test_still_in_the_climb_and_along_the_track_on_a_straight_leg(self):
        dt, n = 0.04, 3001
        t = np.arange(n) * dt
        climb = t < 5.0
        p = np.column_stack([np.zeros(n), np.where(climb, 0.0, 1.5 * (t - 5.0)), np.minimum(t, 5.0) * 0.6])  # up, then north
        yaw = np.radians(25.0)
        R_WV = Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix()
        e_V = along_track_markov(_path_kinematics(p, dt), R_WV, self.vo, np.random.default_rng(5))
        e_W = e_V @ R_WV.T
        np.testing.assert_array_equal(e_W[climb], 0.0)  # the take-off's motion is across the optical axis
        np.testing.assert_allclose(e_W[:, [0, 2]], 0.0, atol=1e-12)  # all of it along north, the track
        assert np.abs(e_W[:, 1]).max() > 0.2
        step = np.abs(np.diff(e_W[:, 1]))
        assert np.percentile(step, 99) < 0.02, np.percentile(step, 99)  # centimetres a frame, not the white 0.78 m

    def test_its_level_is_pos_track_white_m_and_it_decorrelates_over_its_length(self):
        dt, n = 0.04, 12001  # 720 m at 1.5 m/s, 55 correlation lengths
        p = np.column_stack([1.5 * np.arange(n) * dt, np.zeros(n), np.zeros(n)])
        kin = _path_kinematics(p, dt)
        draws = np.array([along_track_markov(kin, np.eye(3), self.vo, np.random.default_rng(k))[:, 0] for k in range(40)])
        tail = draws[:, n // 4:]  # past the start from zero
        assert np.sqrt(np.mean(tail**2)) == pytest.approx(0.78, rel=0.1)
        lag = int(round(TRACK_LENGTH_M / (1.5 * dt)))  # one length: a critically damped process keeps 2/e
        rho = np.mean(tail[:, :-lag] * tail[:, lag:]) / np.mean(tail**2)
        assert rho == pytest.approx(2.0 / np.e, abs=0.1)

    def test_default_stays_white(self):
        assert VoSimConfig().pos_track_length_m == 0.0


def test_time_offset_shifts_the_stamps_only(paper0_clean):
    """sim.vo.time_offset_s (docs/design.md 3.9): the pose of the image taken at t is stamped
    t - t_d, the same pose, arriving at the same time; VO alone still compares it with the truth
    at its image's time."""
    clean = noise_free(default_config("paper-outdoor"))
    d = simulate("paper-outdoor", 0, dataclasses.replace(clean, vo=dataclasses.replace(clean.vo, time_offset_s=0.04)))
    np.testing.assert_allclose(d.vo.t_s, paper0_clean.vo.t_s - 0.04, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(d.vo.p_VC, paper0_clean.vo.p_VC)
    np.testing.assert_array_equal(d.vo.q_VC, paper0_clean.vo.q_VC)
    np.testing.assert_array_equal(d.vo.t_arrival_s, paper0_clean.vo.t_arrival_s)
    assert d.meta["vo_time_offset_s"] == 0.04 and paper0_clean.meta["vo_time_offset_s"] == 0.0
    assert max(vo_alone_rmse(d).values()) < 1e-9
    assert default_config("paper-outdoor").vo.time_offset_s == 0.0


@pytest.mark.parametrize("r", [0.3, 0.99, 0.9995])
def test_second_order_filter_is_lfilter_bit_for_bit(r):
    """The slow error's recursion without scipy.signal: the same bytes as lfilter (the oracle), so
    every simulated flight is what it was."""
    from scipy.signal import lfilter

    from uavpose.sim.vo_emulator import second_order_filter

    w = np.random.default_rng(5).standard_normal((2000, 3))
    w[0] = 0.0
    assert np.array_equal(second_order_filter(0.7, r, w), lfilter([0.7], [1.0, -2.0 * r, r * r], w, axis=0))
