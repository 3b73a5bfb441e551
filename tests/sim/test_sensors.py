"""IMU, magnetometer and range models (DESIGN.md section 12)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from uavpose.config import ImuConfig
from uavpose.geometry import quats_to_rots_scipy
from uavpose.sim.config import RangeSimConfig, SimConfig, noise_free
from uavpose.sim.scenarios import default_config, simulate
from uavpose.sim.sensors import earth_field_W, simulate_range, true_range
from uavpose.sim.trajectory import Kinematics


class TestImu:
    def test_densities_are_the_filters(self, paper0):
        f, n = ImuConfig(), paper0.calib.imu_noise
        assert n.accelerometer_noise_density == f.accelerometer_noise_density
        assert n.accelerometer_random_walk == f.accelerometer_random_walk
        assert n.gyroscope_noise_density == f.gyroscope_noise_density
        assert n.gyroscope_random_walk == f.gyroscope_random_walk

    def test_white_noise_and_bias_in_the_static_window(self, paper0, paper0_clean):
        still = paper0.imu.t_s <= 6.0
        n = paper0.calib.imu_noise
        dt = 1.0 / 200.0
        gyro_err = paper0.imu.gyro_rad_s[still] - paper0_clean.imu.gyro_rad_s[still] - paper0.truth.b_g[still]
        acc_err = paper0.imu.acc_m_s2[still] - paper0_clean.imu.acc_m_s2[still] - paper0.truth.b_a[still]
        # 1201 samples per axis: the sample std is within ~5 % of sigma/sqrt(dt) (3.5 sigma: 7 %)
        np.testing.assert_allclose(gyro_err.std(axis=0), n.gyroscope_noise_density / math.sqrt(dt), rtol=0.07)
        np.testing.assert_allclose(acc_err.std(axis=0), n.accelerometer_noise_density / math.sqrt(dt), rtol=0.07)

    def test_bias_random_walk_size(self):
        cfg = default_config("short-flight")
        steps = [np.diff(simulate("short-flight", s, cfg).truth.b_g, axis=0) for s in range(4)]
        got = np.concatenate(steps).std()
        want = cfg.imu.gyroscope_random_walk * math.sqrt(1.0 / 200.0)
        assert got == pytest.approx(want, rel=0.03)

    def test_turn_on_bias_differs_per_seed(self):
        b0 = np.array([simulate("short-flight", s).truth.b_g[0] for s in range(8)])
        sigma = default_config("short-flight").imu.gyro_turn_on_bias_sigma_rad_s
        assert len(np.unique(b0[:, 0])) == 8
        assert 0.3 * sigma < b0.std() < 2.0 * sigma


class TestMagnetometer:
    def test_direction_matches_inclination_and_declination(self, paper0_clean):
        d = paper0_clean
        idx = np.searchsorted(d.truth.t_s, d.mag.t_s)
        R = quats_to_rots_scipy(d.truth.q_WB[idx])
        m_W = np.einsum("nij,nj->ni", R, d.mag.field_B)
        dip = np.degrees(np.arctan2(-m_W[:, 2], np.linalg.norm(m_W[:, :2], axis=1)))
        dec = np.degrees(np.arctan2(m_W[:, 0], m_W[:, 1]))
        np.testing.assert_allclose(dip, 45.0, atol=1e-9)
        np.testing.assert_allclose(dec, -3.0, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(m_W, axis=1), 50.0, atol=1e-9)
        assert math.degrees(d.calib.mag_inclination_rad) == pytest.approx(45.0)
        assert math.degrees(d.calib.mag_declination_rad) == pytest.approx(-3.0)

    def test_noise_and_hard_iron(self, paper0_clean):
        cfg = default_config("paper-outdoor")
        cfg = dataclasses.replace(cfg, mag=dataclasses.replace(cfg.mag, hard_iron_B_uT=(1.0, -2.0, 0.5)))
        d = simulate("paper-outdoor", 5, cfg)
        err = d.mag.field_B - paper0_clean.mag.field_B
        np.testing.assert_allclose(err.mean(axis=0), [1.0, -2.0, 0.5], atol=0.01)
        np.testing.assert_allclose(err.std(axis=0), 0.1, rtol=0.05)

    def test_earth_field_components(self):
        m = earth_field_W(SimConfig().mag)
        assert m[2] < 0 and m[1] > 0 and m[0] < 0  # down, north, a little west


def _level(z, tilt_deg=0.0):
    n = len(z)
    a = math.radians(tilt_deg)
    R = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    return Kinematics(np.arange(n) * 0.05, np.stack([np.zeros(n), np.zeros(n), z], 1), np.zeros((n, 3)),
                      np.zeros((n, 3)), np.tile(R, (n, 1, 1)), np.zeros((n, 3)))


class TestRange:
    T_BR = np.array(SimConfig().camera.T_BR, dtype=float)

    def test_noise_free_matches_geometry(self, paper0_clean):
        d = paper0_clean
        idx = np.searchsorted(d.truth.t_s, d.range.t_s)
        R = quats_to_rots_scipy(d.truth.q_WB[idx])
        p_WR = d.truth.p_WB[idx] + R @ np.array([0.0, 0.0, -0.1])
        down = R[:, 2, 2]  # the beam is -z_B: its cosine to the downward vertical is R[2, 2]
        expected = (p_WR[:, 2] + 0.4) / down
        ok = np.isfinite(d.range.range_m)
        np.testing.assert_allclose(d.range.range_m[ok], expected[ok], atol=1e-12)
        in_reach = (expected >= 0.2) & (expected <= 6.0)
        np.testing.assert_array_equal(ok, in_reach)  # tilts stay below 30 deg in this flight
        assert ok.sum() > 200 and (~ok).sum() > 200

    def test_tilt_limit(self):
        cfg = noise_free(SimConfig()).range
        rng = np.random.default_rng(0)
        r = simulate_range(_level(np.full(4, 1.0), 29.0), cfg, self.T_BR, -0.4, rng).range_m
        assert np.isfinite(r).all()
        c = math.cos(math.radians(29.0))
        np.testing.assert_allclose(r, (1.4 - 0.1 * c) / c)  # sensor 0.1 m below the IMU along -z_B
        r = simulate_range(_level(np.full(4, 1.0), 31.0), cfg, self.T_BR, -0.4, rng).range_m
        assert np.isnan(r).all()

    def test_reach(self):
        cfg = noise_free(SimConfig()).range
        z = np.array([-0.35, -0.25, 5.5, 5.8])  # ranges 0.05, 0.15, 5.8, 6.1
        r = simulate_range(_level(z), cfg, self.T_BR, -0.4, np.random.default_rng(0)).range_m
        assert np.isnan(r[[0, 3]]).all() and np.isfinite(r[[2]]).all()
        assert np.isnan(r[1])

    def test_dropout_and_spurious_rates(self):
        cfg = RangeSimConfig()
        n = 20000
        kin = _level(np.full(n, 2.0))
        r = simulate_range(kin, cfg, self.T_BR, -0.4, np.random.default_rng(7)).range_m
        true = true_range(kin, self.T_BR, -0.4)[0][0]
        lost = np.isnan(r).mean()
        short = (r < true - 5 * cfg.noise_m).mean()
        assert lost == pytest.approx(cfg.dropout_probability, abs=0.004)  # ~4 sigma of a binomial
        assert short == pytest.approx(cfg.spurious_probability * (1 - cfg.dropout_probability), abs=0.003)
        good = np.abs(r - true) < 5 * cfg.noise_m
        assert r[good].std() == pytest.approx(cfg.noise_m, rel=0.05)
        assert (r[np.isfinite(r)] >= cfg.min_m).all()
