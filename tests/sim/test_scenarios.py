"""Scenarios: determinism, phases, take-off pairs, path, Dataset contents (DESIGN.md 9, 12)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uavpose.config import ScaleConfig
from uavpose.errors import ConfigError
from uavpose.geometry import quats_to_rots_scipy, rots_to_rpy
from uavpose.sim.config import SimConfig
from uavpose.sim.scenarios import default_config, sim_metadata, simulate

STREAMS = {
    "imu": ("t_s", "gyro_rad_s", "acc_m_s2"),
    "mag": ("t_s", "field_B"),
    "range": ("t_s", "range_m"),
    "vo": ("t_s", "p_VC", "q_VC", "t_arrival_s"),
    "truth": ("t_s", "p_WB", "q_WB", "v_WB", "b_a", "b_g"),
}


def _arrays(d):
    return {f"{s}.{a}": getattr(getattr(d, s), a) for s, names in STREAMS.items() for a in names}


class TestDeterminism:
    def test_same_seed_same_bytes(self, paper0):
        again = simulate("paper-outdoor", 0)
        for key, arr in _arrays(paper0).items():
            assert arr.tobytes() == _arrays(again)[key].tobytes(), key

    def test_different_seeds_differ(self, paper0):
        other = _arrays(simulate("paper-outdoor", 1))
        for key, arr in _arrays(paper0).items():
            if key.endswith("t_s") or key.endswith("t_arrival_s"):
                assert arr.tobytes() == other[key].tobytes(), key
            elif not key.startswith("truth.") or key in ("truth.b_a", "truth.b_g"):
                assert arr.tobytes() != other[key].tobytes(), key
        np.testing.assert_array_equal(paper0.truth.p_WB, other["truth.p_WB"])  # the motion is fixed


class TestPaperOutdoor:
    def test_duration_path_and_height(self, paper0):
        m = paper0.meta
        assert 120.0 <= paper0.imu.t_s[-1] <= 180.0
        assert 140.0 <= m["path_length_m"] <= 160.0
        p, t = paper0.truth.p_WB, paper0.truth.t_s
        cruise = (t > 26.0) & (t < 120.0)
        assert p[cruise, 2].min() >= 5.0 and p[cruise, 2].max() <= 10.0
        # mostly northward: the y extent dominates the x extent
        assert np.ptp(p[:, 1]) > 5.0 * np.ptp(p[:, 0])
        speed = np.linalg.norm(paper0.truth.v_WB[:, :2], axis=1)
        assert 2.0 <= speed.max() <= 3.0

    def test_static_segment_is_static(self, paper0, paper0_clean):
        for d in (paper0, paper0_clean):
            still = d.truth.t_s <= d.meta["phases"]["static"][1]
            assert np.ptp(d.truth.p_WB[still], axis=0).max() == 0.0
            assert np.abs(d.truth.v_WB[still]).max() == 0.0
            assert np.ptp(d.truth.q_WB[still], axis=0).max() == 0.0
        still = paper0_clean.imu.t_s <= 6.0
        assert np.abs(paper0_clean.imu.gyro_rad_s[still]).max() == 0.0
        np.testing.assert_allclose(paper0_clean.imu.acc_m_s2[still], np.tile([0, 0, 9.81], (still.sum(), 1)), atol=1e-12)
        yaw = rots_to_rpy(quats_to_rots_scipy(paper0.truth.q_WB[:1]))[0, 2]
        assert np.degrees(yaw) == pytest.approx(30.0)
        np.testing.assert_array_equal(paper0.truth.p_WB[0], 0.0)

    def test_takeoff_gives_8_to_10_valid_half_second_pairs(self, paper0_clean):
        d, scale = paper0_clean, ScaleConfig()
        t0, t1 = d.meta["phases"]["takeoff"]
        r = d.range.range_m
        cal = d.calib
        n_valid = 0
        for a in np.arange(t0, t1 - 1e-9, scale.pair_dt_s):
            i, j = np.searchsorted(d.range.t_s, [a - 1e-9, a + scale.pair_dt_s - 1e-9])
            ends = r[[i, j]]
            in_reach = np.isfinite(ends).all() and (ends >= cal.range_min_m).all() and (ends <= cal.range_max_m).all()
            n_valid += bool(in_reach and abs(ends[1] - ends[0]) >= scale.min_dh_m)
        assert 8 <= n_valid <= 10
        climb = d.truth.p_WB[np.searchsorted(d.truth.t_s, t1), 2]
        assert climb == pytest.approx(3.0, abs=0.05)

    def test_range_on_the_ground_reads_about_0_3_m(self, paper0):
        on_ground = paper0.range.t_s <= 6.0
        assert np.nanmedian(paper0.range.range_m[on_ground]) == pytest.approx(0.3, abs=0.005)
        assert paper0.meta["ground_z_m"] == pytest.approx(-0.4)

    def test_dataset_contents(self, paper0):
        d = paper0
        assert len(d.truth) == len(d.imu) and np.array_equal(d.truth.t_s, d.imu.t_s)
        assert np.diff(d.imu.t_s).mean() == pytest.approx(1 / 200)
        assert np.diff(d.mag.t_s).mean() == pytest.approx(1 / 100)
        assert np.diff(d.range.t_s).mean() == pytest.approx(1 / 20)
        assert np.diff(d.vo.t_s).mean() == pytest.approx(1 / 25)
        np.testing.assert_allclose(d.vo.t_arrival_s - d.vo.t_s, 0.040)
        assert d.vo.t_s[0] == pytest.approx(6.0) and d.meta["vo_start_s"] == pytest.approx(6.0)
        cam = d.calib.camera
        assert (cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy) == (752, 480, 458.0, 458.0, 376.0, 240.0)
        assert d.calib.imu_noise.rate_hz == 200.0
        m = sim_metadata(d)
        assert m["scale_truth"] == 18.265 and np.asarray(m["T_WV_truth"]).shape == (4, 4)
        assert d.meta["simulated"] is True and d.meta["seed"] == 0

    def test_camera_looks_forward_20_deg_down(self, paper0):
        z_C_in_B = paper0.calib.T_BC[:3, 2]
        np.testing.assert_allclose(z_C_in_B, [np.cos(np.radians(20)), 0.0, -np.sin(np.radians(20))], atol=1e-12)


class TestShortFlight:
    def test_short_flight(self):
        d = simulate("short-flight", 3)
        assert 25.0 <= d.imu.t_s[-1] <= 35.0
        assert d.meta["phases"]["static"] == [0.0, 6.0]
        # stays low: the range sensor sees the ground after the take-off
        after = d.range.t_s > 11.0
        assert np.isfinite(d.range.range_m[after]).mean() > 0.9
        assert np.linalg.norm(d.truth.v_WB[:, :2], axis=1).max() > 1.0


class TestErrors:
    def test_unknown_scenario(self):
        with pytest.raises(ConfigError, match="unknown scenario"):
            simulate("nope")
        with pytest.raises(ConfigError, match="unknown scenario"):
            default_config("nope")

    def test_rate_must_divide_imu_rate(self):
        cfg = default_config("short-flight")
        bad = dataclasses.replace(cfg, vo=dataclasses.replace(cfg.vo, rate_hz=30.0))
        with pytest.raises(ConfigError, match="vo.rate_hz"):
            simulate("short-flight", 0, bad)

    def test_motion_before_static_end_is_refused(self):
        cfg = default_config("short-flight")
        traj = dataclasses.replace(cfg.trajectory, speed_knots=((0.0, 0.0), (3.0, 1.0), (20.0, 1.0)))
        with pytest.raises(ConfigError, match="moves before"):
            simulate("short-flight", 0, dataclasses.replace(cfg, trajectory=traj))

    def test_knot_times_must_increase(self):
        cfg: SimConfig = default_config("short-flight")
        traj = dataclasses.replace(cfg.trajectory, yaw_knots_deg=((0.0, 30.0), (0.0, 40.0)))
        with pytest.raises(ConfigError, match="yaw_knots_deg"):
            simulate("short-flight", 0, dataclasses.replace(cfg, trajectory=traj))
