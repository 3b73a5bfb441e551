"""Alignment without a static window: on the lowest-dynamics stretch, the specific force and the
field rotated by the gyro into the body at the window's start; flagged in motion."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from uavpose.align import StaticWindow, find_static_window
from uavpose.align_motion import align, body_rotations, find_alignment_window, low_dynamics_window, moving_alignment
from uavpose.config import Config
from uavpose.dataset import ImuStream
from uavpose.errors import InputError
from uavpose.geometry import quat_to_rot, quats_to_rots, rots_to_rpy, so3_exp
from uavpose.pipeline import run_pipeline
from uavpose.sim.scenarios import simulate

T_CUT = 12.5  # short-flight: mid-way through the yaw turn after take-off, before the acceleration


def _from(stream, t0: float):
    n, sel = len(stream.t_s), stream.t_s >= t0
    return type(stream)(**{f.name: (v[sel] if isinstance(v := getattr(stream, f.name), np.ndarray) and v.ndim
                                    and len(v) == n else v) for f in dataclasses.fields(stream)})


def _in_flight(seed: int):
    """short-flight from T_CUT on, without VO: the recording starts turning and accelerating."""
    ds = simulate("short-flight", seed)
    return dataclasses.replace(ds, vo=None, **{n: _from(getattr(ds, n), T_CUT) for n in ("imu", "mag", "range", "truth")})


def _cfg(**align) -> Config:
    c = Config()
    return dataclasses.replace(c, align=dataclasses.replace(c.align, **align))


def test_body_rotations_integrate_the_gyro():
    t = np.arange(101) * 0.01
    w = np.tile([0.0, 0.0, 0.5], (101, 1))
    imu = ImuStream(t, w, np.tile([0.0, 0.0, 9.81], (101, 1)))
    R = body_rotations(imu, 0, 101)
    assert np.allclose(R[-1], so3_exp(np.array([0.0, 0.0, 0.5])), atol=1e-12)


def test_without_a_static_window_the_steadiest_stretch_is_taken_unless_refused():
    ds = _in_flight(0)
    with pytest.raises(InputError, match="no static window"):
        find_static_window(ds.imu, _cfg(min_static_s=60.0))
    w = find_alignment_window(ds.imu, _cfg(min_static_s=60.0, motion_search_s=2.0))
    assert w.in_motion and T_CUT <= w.t_start_s <= T_CUT + 2.0 and w.t_end_s - w.t_start_s == pytest.approx(1.0)
    with pytest.raises(InputError, match="no static window"):
        find_alignment_window(ds.imu, _cfg(min_static_s=60.0, in_motion=False))
    assert not find_alignment_window(simulate("short-flight", 0).imu, Config()).in_motion


def test_no_stretch_near_gravity_is_refused_by_name():
    t = np.arange(2000) / 200.0
    imu = ImuStream(t, np.zeros((2000, 3)), np.tile([0.0, 0.0, 4.0], (2000, 1)))
    with pytest.raises(InputError, match="no stretch of 1.0 s .* averages gravity"):
        low_dynamics_window(imu, Config())
    with pytest.raises(InputError, match="no static window .*units not m/s"):  # the static refusal, with its hint
        find_alignment_window(imu, Config())


def test_the_gyro_looking_like_deg_per_s_is_still_refused_with_its_hint():
    t = np.arange(2000) / 200.0
    imu = ImuStream(t, np.tile([10.0, -20.0, 15.0], (2000, 1)), np.tile([0.0, 0.0, 9.81], (2000, 1)))
    with pytest.raises(InputError, match="units deg/s"):
        find_alignment_window(imu, Config())


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_aligned_in_a_turn_roll_and_pitch_are_within_2_deg(seed):
    ds = _in_flight(seed)
    cfg = _cfg(min_static_s=60.0, motion_search_s=2.0)
    window = find_alignment_window(ds.imu, cfg)
    a = moving_alignment(ds.imu, ds.mag, window, cfg, ds.calib.mag_inclination_rad, ds.calib.mag_declination_rad)
    k = np.searchsorted(ds.truth.t_s, window.t_start_s)
    turned = np.degrees(np.linalg.norm(np.unwrap(rots_to_rpy(quats_to_rots(ds.truth.q_WB[k:k + 200]))[:, 2])[[0, -1]]
                                       @ [-1, 1]))
    assert turned > 5.0  # the window is not still: the body turns by degrees within it
    res = run_pipeline(ds, cfg, align_window=window)
    assert res.alignment.window.in_motion
    for R_est, t in ((a.R_WB_coarse, window.t_start_s), (quat_to_rot(res.q_WB[0]), res.t_s[0])):
        R_true = quat_to_rot(ds.truth.q_WB[np.searchsorted(ds.truth.t_s, t)])
        tilt_err = np.degrees(np.abs(rots_to_rpy(R_est[None])[0, :2] - rots_to_rpy(R_true[None])[0, :2]))
        assert tilt_err.max() < 2.0, (t, tilt_err)
    yaw_err = np.degrees(rots_to_rpy((a.R_WB_coarse @ quat_to_rot(ds.truth.q_WB[k]).T)[None])[0, 2])
    assert abs(yaw_err) < 1.0, yaw_err  # the field turned with the body: ~6 deg off without the gyro's rotation


def test_a_static_window_given_as_a_tuple_stays_static():
    ds = simulate("short-flight", 0)
    res = run_pipeline(ds, Config(), align_window=(0.5, 5.5))
    assert res.alignment.window == StaticWindow(0.5, 5.5)


def _vibrating_then_moving(gyro_bias=(0.02, -0.03, 0.07), seconds=12.0, still_s=6.0) -> ImuStream:
    """Motors running on the ground for ``still_s`` (vibration at 73, 117 and 151 Hz, a large gyro
    turn-on bias), then a turn with an acceleration."""
    rate = 200.0
    t = np.arange(int(seconds * rate)) / rate
    rng = np.random.default_rng(7)
    vib = sum(0.3 * np.sin(2 * np.pi * f * t[:, None] + rng.uniform(0, 2 * np.pi, 3)) for f in (73.0, 117.0, 151.0))
    acc = np.array([0.0, 0.0, 9.81]) + vib + 0.01 * rng.standard_normal((len(t), 3))
    gyro = np.array(gyro_bias) + 0.01 * vib + 1e-3 * rng.standard_normal((len(t), 3))
    moving = t >= still_s
    acc[moving, 0] += 1.5 * np.sin(2 * np.pi * 0.5 * (t[moving] - still_s))
    gyro[moving, 2] += 0.5 * np.sin(2 * np.pi * 0.3 * (t[moving] - still_s))
    return ImuStream(t, gyro, acc)


def test_still_under_vibration_is_found_with_the_gyro_bias():
    imu = _vibrating_then_moving()
    with pytest.raises(InputError, match="no static window"):
        find_static_window(imu, Config())
    w = find_alignment_window(imu, Config())
    assert w.vibrating and not w.in_motion and w.t_start_s == 0.0 and 5.0 <= w.t_end_s <= 6.5
    from uavpose.align import fine_alignment

    a = fine_alignment(imu, None, w, Config())
    assert np.allclose(a.filter.x.b_g, [0.02, -0.03, 0.07], atol=2e-3)


def test_a_gyro_bias_beyond_a_turn_on_bias_is_not_still_under_vibration():
    imu = _vibrating_then_moving(gyro_bias=(0.2, -0.3, 0.1))  # 21 deg/s: wrong units or turning
    with pytest.raises(InputError, match="no static window"):
        find_alignment_window(imu, _cfg(in_motion=False))


V101 = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "euroc_V1_01"


@pytest.mark.data
@pytest.mark.skipif(not V101.is_dir(), reason=f"real data folder {V101} absent")
def test_euroc_v101_with_its_motors_running_is_still_under_vibration():
    """V1_01 with the defaults: the datasheet detector finds no static window (the motors run on
    the ground until the take-off at ~5.2 s); averaged over 0.1 s the IMU is still, and the fine
    alignment on it gives the tilt and the gyro bias of vicon2gt."""
    from uavpose.app.run import resolve_config
    from uavpose.io import read_dataset
    from uavpose.io.truth import truth_from_file

    ds = read_dataset(V101)
    cfg = resolve_config(None, ds)[0]
    with pytest.raises(InputError, match="no static window"):
        find_static_window(ds.imu, cfg)
    w = find_alignment_window(ds.imu, cfg)
    assert w.vibrating and w.t_start_s == ds.imu.t_s[0] and w.t_end_s <= ds.imu.t_s[0] + 5.2
    a = align(ds.imu, ds.mag, w, cfg)
    truth = truth_from_file(V101 / "groundtruth_alternatives/openvins_vicon2gt_V1_01_easy.csv", ds.t0_ns)
    k = np.searchsorted(truth.t_s, w.t_end_s)
    up_est, up_true = quat_to_rot(a.filter.x.q_WB).T[:, 2], quat_to_rot(truth.q_WB[k]).T[:, 2]
    assert np.degrees(np.arccos(min(1.0, up_est @ up_true))) < 2.0  # measured 0.87 deg
    assert np.abs(a.filter.x.b_g - truth.b_g[k]).max() < 3e-3  # measured 1.3e-3 rad/s
