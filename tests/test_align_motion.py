"""Alignment without a static window: on the lowest-dynamics stretch, the specific force and the
field rotated by the gyro into the body at the window's start; flagged in motion."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uavpose.align import StaticWindow, find_static_window
from uavpose.align_motion import body_rotations, find_alignment_window, low_dynamics_window, moving_alignment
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
