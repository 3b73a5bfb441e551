"""Initial alignment (DESIGN.md section 5) on static data built here directly: a constant attitude
(roll 5, pitch -3, yaw 40 deg in ENU), specific force R^T [0, 0, g] plus white noise at the
filter's densities (200 Hz, 10 s), magnetometer R^T m_W (inclination 45, declination -3 deg)
* 50 uT plus 0.1 uT noise, gyro = constant bias plus white noise."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.align import (
    StaticWindow,
    coarse_alignment,
    find_static_window,
    fine_alignment,
    static_thresholds,
    world_field_direction,
)
from uavpose.config import Config
from uavpose.dataset import ImuStream, MagStream
from uavpose.errors import InputError
from uavpose.filter.eskf import Idx
from uavpose.geometry import quat_to_rot, rot_to_rpy, rpy_to_rot, so3_log, wrap_angle

CFG = Config()
G = CFG.filter.gravity_m_s2
RATE = CFG.imu.rate_hz
RPY_TRUE = np.radians([5.0, -3.0, 40.0])
R_TRUE = rpy_to_rot(RPY_TRUE)
INCL, DECL = np.radians(45.0), np.radians(-3.0)
B_G = np.radians([0.05, -0.08, 0.03])  # constant gyro bias [rad/s]
SEED = 2017


def _static(duration_s: float = 10.0, b_a: np.ndarray | None = None, seed: int = SEED,
            r_wb: np.ndarray = R_TRUE) -> tuple[ImuStream, MagStream]:
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * RATE)) + 1
    t = np.arange(n) / RATE
    imu = CFG.imu
    acc = r_wb.T @ np.array([0.0, 0.0, G]) + (np.zeros(3) if b_a is None else b_a)
    acc = acc + imu.accelerometer_noise_density * np.sqrt(RATE) * rng.normal(size=(n, 3))
    gyro = B_G + imu.gyroscope_noise_density * np.sqrt(RATE) * rng.normal(size=(n, 3))
    field = 50.0 * r_wb.T @ world_field_direction(INCL, DECL) + 0.1 * rng.normal(size=(n, 3))
    return ImuStream(t, gyro, acc), MagStream(t, field)


def _rpy_error_deg(r_est: np.ndarray, r_true: np.ndarray = R_TRUE) -> np.ndarray:
    return np.degrees(np.abs(wrap_angle(rot_to_rpy(r_est) - rot_to_rpy(r_true))))


# ---------------------------------------------------------------- coarse


@pytest.mark.parametrize("inclination", [None, INCL])
def test_coarse_alignment_recovers_attitude(inclination) -> None:
    """Measured: roll/pitch 0.0008 deg, yaw 0.0034 deg (10 s of samples averaged)."""
    imu, mag = _static()
    r0 = coarse_alignment(imu.acc_m_s2.mean(axis=0), mag.field_B.mean(axis=0), inclination, DECL)
    err = _rpy_error_deg(r0)
    assert err[0] < 0.1 and err[1] < 0.1
    assert err[2] < 1.0
    np.testing.assert_allclose(r0.T @ r0, np.eye(3), atol=1e-14)
    assert np.linalg.det(r0) == pytest.approx(1.0)


@pytest.mark.parametrize("rpy_deg", [(5, -3, 40), (170, -60, -135), (-100, 80, 10), (0, 0, 179), (-45, 30, -90)])
def test_coarse_alignment_all_quadrants_noise_free(rpy_deg) -> None:
    """P1, P2 with atan2 in all quadrants and TRIAD: exact for noise-free data, upside down too."""
    r = rpy_to_rot(np.radians(rpy_deg))
    f = r.T @ np.array([0.0, 0.0, G])
    m = 50.0 * r.T @ world_field_direction(INCL, DECL)
    np.testing.assert_allclose(coarse_alignment(f, m, INCL, DECL), r, atol=1e-12)
    np.testing.assert_allclose(coarse_alignment(f, m, None, DECL), r, atol=1e-12)
    r_nomag = coarse_alignment(f, None)
    np.testing.assert_allclose(rot_to_rpy(r_nomag)[:2], rot_to_rpy(r)[:2], atol=1e-12)


def test_without_magnetometer_yaw_is_zero_by_construction() -> None:
    imu, _ = _static()
    r0 = coarse_alignment(imu.acc_m_s2.mean(axis=0), None)
    rpy = rot_to_rpy(r0)
    assert rpy[2] == 0.0
    assert r0[1, 0] == 0.0  # body x projected on the horizontal is W's x
    err = _rpy_error_deg(r0)
    assert err[0] < 0.1 and err[1] < 0.1


def test_field_parallel_to_gravity_is_input_error() -> None:
    with pytest.raises(InputError, match="parallel"):
        coarse_alignment(np.array([0.0, 0.0, G]), np.array([0.0, 0.0, -40.0]), None, 0.0)


def test_horizontal_acc_bias_tilts_by_bias_over_g() -> None:
    """DESIGN.md 5.3: a horizontal accelerometer bias is read as tilt, dtheta = (b_a x u_B) / g.
    Measured: the tilt error equals the prediction to 7e-8 rad (same noise with and without bias)."""
    b_a = np.array([0.02, -0.01, 0.0])
    imu, _ = _static(b_a=b_a)
    imu0, _ = _static()
    r_biased = coarse_alignment(imu.acc_m_s2.mean(axis=0), None)
    r_clean = coarse_alignment(imu0.acc_m_s2.mean(axis=0), None)
    dtheta = so3_log(r_clean.T @ r_biased)  # body frame
    u_b = R_TRUE.T @ np.array([0.0, 0.0, 1.0])
    # the part about u_B is the yaw convention following the tilt (no magnetometer), not tilt
    tilt = dtheta - (dtheta @ u_b) * u_b
    predicted = np.cross(b_a, u_b) / G
    np.testing.assert_allclose(tilt, predicted, rtol=0, atol=1e-6)
    assert np.linalg.norm(tilt) == pytest.approx(np.linalg.norm(b_a - (b_a @ u_b) * u_b) / G, rel=0.02)


# ---------------------------------------------------------------- fine


def test_fine_alignment_attitude_and_gyro_bias() -> None:
    """Measured: roll 0.008, pitch 0.006, yaw 0.035 deg; horizontal b_g error 5.5e-5 and 7.7e-5
    rad/s with P sigma 6.5e-5 and 7.3e-5 (the mean over 10 s alone: sigma_g / sqrt(10 s) = 5.5e-5).
    Bound on b_g: 3 sigma of P and 2e-4 rad/s (0.011 deg/s)."""
    imu, mag = _static()
    res = fine_alignment(imu, mag, StaticWindow(0.0, 10.0), CFG, None, DECL)
    kf = res.filter
    assert res.used_magnetometer
    err = _rpy_error_deg(quat_to_rot(kf.x.q_WB))
    assert err[0] < 0.1 and err[1] < 0.1 and err[2] < 1.0
    bg_err = np.abs(kf.x.b_g - B_G)
    bg_sigma = np.sqrt(np.diag(kf.P)[Idx.bg])
    assert (bg_err[:2] < 3.0 * bg_sigma[:2]).all()
    assert (bg_err[:2] < 2e-4).all()
    assert bg_err[2] < 3.0 * bg_sigma[2]
    # the window is half-open [t_start, t_end): the filter sits at the last sample before t_end
    assert kf.t_s == imu.t_s[np.searchsorted(imu.t_s, 10.0) - 1]
    assert kf.counts["zupt"]["accepted"] > 100 and kf.counts["mag_heading"]["accepted"] > 50
    assert kf.counts["mag_heading"]["gated"] == 0
    np.testing.assert_allclose(kf.x.p_WB, 0.0, atol=1e-4)
    np.testing.assert_allclose(kf.x.v_WB, 0.0, atol=1e-3)


def test_fine_alignment_without_magnetometer_keeps_yaw_zero() -> None:
    imu, mag = _static()
    for m, cfg in ((None, CFG), (mag, Config(align=type(CFG.align)(use_magnetometer=False)))):
        res = fine_alignment(imu, m, StaticWindow(0.0, 10.0), cfg, None, DECL)
        assert not res.used_magnetometer
        rpy = rot_to_rpy(quat_to_rot(res.filter.x.q_WB))
        assert abs(np.degrees(rpy[2])) < 0.01  # measured 3e-4 deg
        err = _rpy_error_deg(quat_to_rot(res.filter.x.q_WB))
        assert err[0] < 0.1 and err[1] < 0.1


def test_fine_alignment_cannot_separate_horizontal_acc_bias_and_says_so() -> None:
    """With b_a,h = (0.02, -0.01) m/s^2 the fine alignment's tilt error is still (b_a x u_B)/g
    (measured: 2.2e-4 rad from it, P tilt sigma 3.7e-4), the horizontal b_a keeps its prior sigma, and P's tilt
    sigma is not below the prior b_a sigma over g."""
    b_a = np.array([0.02, -0.01, 0.0])
    imu, mag = _static(b_a=b_a)
    kf = fine_alignment(imu, mag, StaticWindow(0.0, 10.0), CFG, None, DECL).filter
    dtheta = so3_log(R_TRUE.T @ quat_to_rot(kf.x.q_WB))  # body frame
    u_b = R_TRUE.T @ np.array([0.0, 0.0, 1.0])
    predicted = np.cross(b_a, u_b) / G
    tilt = dtheta - (dtheta @ u_b) * u_b  # the part about horizontal axes
    np.testing.assert_allclose(tilt, predicted - (predicted @ u_b) * u_b, rtol=0, atol=3e-4)
    sig = np.sqrt(np.diag(kf.P))
    prior_ba = CFG.align.initial_ba_sigma_m_s2
    assert (sig[Idx.ba][:2] > 0.95 * prior_ba).all()  # unobservable: the prior stays
    assert sig[Idx.ba][2] < 0.3 * prior_ba  # vertical b_a is observed
    assert (sig[Idx.theta][:2] > 0.9 * prior_ba / G).all()


# ---------------------------------------------------------------- static detection


def _static_then_moving(static_s: float, total_s: float, seed: int = SEED) -> ImuStream:
    imu, _ = _static(total_s, seed=seed)
    t = imu.t_s
    moving = t >= static_s
    gyro, acc = imu.gyro_rad_s.copy(), imu.acc_m_s2.copy()
    gyro[moving] += np.array([0.1, -0.2, 0.5])
    acc[moving] += np.column_stack([np.sin(3 * t), np.cos(2 * t), 0.5 * np.sin(5 * t)])[moving]
    return ImuStream(t, gyro, acc)


def test_find_static_window_static_then_moving() -> None:
    imu = _static_then_moving(5.0, 12.0)
    w = find_static_window(imu, CFG)
    assert w.t_start_s == pytest.approx(0.0)
    step = CFG.align.window_s / 4
    assert 5.0 - step - 1e-9 <= w.t_end_s <= 5.0 + 1e-9
    assert w.t_end_s - w.t_start_s >= CFG.align.min_static_s


def test_find_static_window_skips_a_short_static_run() -> None:
    """Static 1.5 s (< min_static_s), moving until 4 s, then static: the later run is found."""
    imu = _static_then_moving(1.5, 12.0)
    t = imu.t_s
    gyro, acc = imu.gyro_rad_s.copy(), imu.acc_m_s2.copy()
    clean, _ = _static(12.0, seed=SEED + 1)
    late = t >= 4.0
    gyro[late], acc[late] = clean.gyro_rad_s[late], clean.acc_m_s2[late]
    w = find_static_window(ImuStream(t, gyro, acc), CFG)
    assert 4.0 <= w.t_start_s <= 4.0 + CFG.align.window_s / 4 + 1e-9
    assert w.t_end_s == pytest.approx(12.0, abs=CFG.align.window_s / 4 + 1e-9)


def test_find_static_window_never_static_raises_clear_error() -> None:
    imu = _static_then_moving(0.0, 8.0)
    with pytest.raises(InputError, match=r"no static window of 2.0 s found .*--align-window"):
        find_static_window(imu, CFG)


def test_static_thresholds_from_noise_densities() -> None:
    acc_thr, gyro_thr = static_thresholds(CFG)
    imu = CFG.imu
    assert acc_thr == max(CFG.align.acc_std_floor_m_s2, 5.0 * imu.accelerometer_noise_density * np.sqrt(RATE))
    assert gyro_thr == pytest.approx(
        max(CFG.align.gyro_mean_floor_rad_s, 5.0 * imu.gyroscope_noise_density * np.sqrt(RATE) * np.sqrt(3.0)))
    # the simulated static data is well inside them
    static, _ = _static()
    assert np.linalg.norm(static.acc_m_s2, axis=1).std() < 0.5 * acc_thr
    assert np.linalg.norm(static.gyro_rad_s, axis=1).mean() < gyro_thr
