"""The gyro as the VO's rotation prior (vo/gyro.py), its use in the two-view initializer, and the
VO-vs-gyro rotation check (eval/rotation_check.py)."""

import dataclasses

import numpy as np
import pytest

from uavpose.eval.rotation_check import estimate_time_offset, vo_gyro_rotation_errors
from uavpose.geometry import make_pose, rotation_angle_deg, rots_to_quats, rpy_to_rot, so3_exp
from uavpose.sim.frontend_loop import camera_poses
from uavpose.sim.scenarios import simulate
from uavpose.vo.camera import Camera
from uavpose.vo.gyro import GyroPrior
from uavpose.vo.geom import project_K
from uavpose.vo.init import derotated_flow, select_motion, two_view

from uavpose.sim.render import default_camera
from uavpose.vo.config import VoConfig

from .vo_helpers import rendered_pair

CAM = default_camera()
CFG = VoConfig()



@pytest.fixture(scope="module")
def short():
    return simulate("short-flight", 0)


def test_prior_is_the_camera_rotation_of_the_simulated_flight(short):
    g = GyroPrior(short.imu.t_s, short.imu.gyro_rad_s, short.calib.T_BC)
    for a, b in ((1000, 1008), (2400, 2600), (3000, 3200)):
        T = camera_poses(short, np.array([a, b]))
        R_true = T[0, :3, :3].T @ T[1, :3, :3]
        # the simulated gyro's noise and bias over <= 1 s: well under 0.3 deg
        assert rotation_angle_deg(g.rotation(short.truth.t_s[a], short.truth.t_s[b]), R_true) < 0.3
    assert rotation_angle_deg(g.rotation(20.0, 20.0), np.eye(3)) < 1e-4  # rounding of 4000 products
    assert not g.covers(short.imu.t_s[-1] + 1.0) and g.covers(short.imu.t_s[0])


def test_from_imu_removes_the_turn_on_bias_of_the_still_start(short, caplog):
    """The climb turns the camera not at all; over its first 2 s the raw gyro's turn-on bias
    (0.1 deg/s per axis, the simulator's datasheet figure) turns the prior by tenths of a degree,
    the bias of the static window before it by hundredths."""
    raw = GyroPrior(short.imu.t_s, short.imu.gyro_rad_s, short.calib.T_BC)
    fixed = GyroPrior.from_imu(short.imu, short.calib.T_BC)
    a, b = np.searchsorted(short.truth.t_s, [6.0, 8.0])
    T = camera_poses(short, np.array([a, b]))
    R_true = T[0, :3, :3].T @ T[1, :3, :3]
    err = {name: rotation_angle_deg(g.rotation(6.0, 8.0), R_true) for name, g in (("raw", raw), ("fixed", fixed))}
    assert err["fixed"] < 0.05 < 0.15 < err["raw"], err
    moving = dataclasses.replace(short.imu, t_s=short.imu.t_s[a * 2:], gyro_rad_s=short.imu.gyro_rad_s[a * 2:] + 0.5,
                                 acc_m_s2=short.imu.acc_m_s2[a * 2:])
    with caplog.at_level("WARNING", logger="uavpose.vo.gyro"):
        GyroPrior.from_imu(moving, short.calib.T_BC)
    assert [r.getMessage() for r in caplog.records] == [
        "VO gyro prior: no static window in the IMU, the gyro's bias is not removed"]


def test_prior_interpolates_inside_an_imu_interval():
    t = np.arange(0.0, 1.0, 0.005)
    w = np.tile([0.0, 0.0, 0.5], (len(t), 1))
    g = GyroPrior(t, w, np.eye(3))
    R = g.rotation(0.1, 0.1025)  # half an interval
    assert rotation_angle_deg(R, so3_exp(np.array([0.0, 0.0, 0.5 * 0.0025]))) < 1e-5  # rounding of 20 products
    g2 = GyroPrior(t, w, np.eye(3), time_offset_s=-0.05)  # t_d: the image stamped t was taken at IMU time t - 0.05
    assert rotation_angle_deg(g2.rotation(0.15, 0.35), g.rotation(0.1, 0.3)) < 1e-5


def test_derotated_flow_removes_a_pure_rotation():
    K = Camera.from_model(CAM).K
    x1 = np.array([[100.0, 100.0], [400.0, 300.0], [600.0, 50.0]])
    R21 = so3_exp(np.radians([1.0, -2.0, 3.0]))
    h = np.column_stack([x1, np.ones(3)]) @ (K @ R21 @ np.linalg.inv(K)).T
    x2 = h[:, :2] / h[:, 2:]
    assert np.abs(x2 - x1).max() > 10
    assert derotated_flow(K, R21, x1, x2).max() < 1e-9


def test_rotation_with_its_prior_is_still_and_does_not_initialize():
    """A 4 deg pitch moves the image by tens of pixels; with the gyro's rotation the derotated flow is
    nil, so the pair is still and not even tried."""
    motion = make_pose(rpy_to_rot(np.radians([0.0, 4.0, 0.0])), np.zeros(3))
    f0, f1, _, _ = rendered_pair(7, motion)
    K = Camera.from_model(CAM).K
    R21 = np.linalg.inv(motion)[:3, :3]
    res, n = two_view(f0, f1, K, CFG, R21_prior=R21)
    assert res is None and n >= CFG.init_min_matches


@pytest.mark.slow
def test_prior_does_not_change_a_good_initialization():
    motion = make_pose(rpy_to_rot(np.radians([1.0, -2.0, 0.5])), np.array([0.6, 0.05, 0.1]))
    f0, f1, T0, T1 = rendered_pair(5, motion)
    T21 = np.linalg.inv(T1) @ T0
    res, _ = two_view(f0, f1, Camera.from_model(CAM).K, CFG, R21_prior=T21[:3, :3])
    assert res is not None
    assert rotation_angle_deg(res.T21[:3, :3], T21[:3, :3]) < 0.5


def test_a_motion_only_the_gyro_gives_needs_more_parallax():
    """The initializer's rule (docs/design.md 13.2): a motion that none of the essential matrix's
    hypotheses gives, only the gyro's, must show init_prior_min_parallax_deg (2 deg) of parallax, not
    ORB-SLAM's 1 deg; the same motion among the images' own hypotheses needs only the 1 deg."""
    rng = np.random.default_rng(4)
    K = Camera.from_model(CAM).K
    p1 = np.column_stack([rng.uniform(-2, 2, 300), rng.uniform(-1.5, 1.5, 300), rng.uniform(8, 10, 300)])
    R = rpy_to_rot(np.radians([0.5, -1.0, 0.3]))
    t = np.array([0.25, 0.02, 0.0])  # 1.4-1.8 deg of parallax at 8-10 m
    x1, x2 = project_K(K, p1), project_K(K, p1 @ R.T + t)
    w, tn = np.ones(len(x1)), t / np.linalg.norm(t)
    own, _, _ = select_motion([(R, tn)], K, x1, x2, w, CFG, len(x1), 0.7, n_own=1)
    assert own is not None and 1.0 < own[4] < 2.0
    assert select_motion([(R, tn)], K, x1, x2, w, CFG, len(x1), 0.7, n_own=0)[0] is None
    lax = dataclasses.replace(CFG, init_prior_min_parallax_deg=1.0)
    assert select_motion([(R, tn)], K, x1, x2, w, lax, len(x1), 0.7, n_own=0)[0] is not None
    # an own hypothesis that is the same motion as the gyro's (0.2 deg apart): the 1 deg rule
    near = R @ so3_exp(np.radians([0.2, 0.0, 0.0]))
    assert select_motion([(R, -tn), (near, tn), (R, tn)], K, x1, x2, w, CFG, len(x1), 0.7, n_own=2)[0] is not None
    assert select_motion([(R, -tn), (R, tn)], K, x1, x2, w, CFG, len(x1), 0.7, n_own=1)[0] is None


def _vo_from_truth(ds, idx, noise_deg, rng):
    T = camera_poses(ds, idx)
    R = T[:, :3, :3] @ np.stack([so3_exp(v) for v in rng.normal(0, np.radians(noise_deg), (len(idx), 3))])
    return ds.truth.t_s[idx], rots_to_quats(R)


def test_rotation_check_measures_the_vo_and_finds_the_offset(short):
    rng = np.random.default_rng(3)
    idx = np.arange(1200, len(short.truth.t_s) - 400, 8)
    t, q = _vo_from_truth(short, idx, 0.2, rng)
    seg = np.zeros(len(t), int)
    r = vo_gyro_rotation_errors(t, q, seg, short.imu.t_s, short.imu.gyro_rad_s, short.calib.T_BC)
    # two frames' 0.2 deg per axis: |e| ~ 0.2 sqrt(2) sqrt(3) x Maxwell median ~ 0.47 deg
    assert r["windows"] > 100 and 0.3 < r["median_deg"] < 0.7
    # the VO's stamps 40 ms late against the IMU (t_d = -40 ms, the filter's sign): found within a grid step
    d, r2 = estimate_time_offset(t + 0.04, q, seg, short.imu.t_s, short.imu.gyro_rad_s, short.calib.T_BC)
    assert d == pytest.approx(-0.04, abs=0.006)
    assert r2["median_deg"] < 0.7
    # windows do not cross segments
    seg2 = (np.arange(len(t)) % 2).astype(int)
    assert vo_gyro_rotation_errors(t, q, seg2, short.imu.t_s, short.imu.gyro_rad_s, short.calib.T_BC)["windows"] < r["windows"]
