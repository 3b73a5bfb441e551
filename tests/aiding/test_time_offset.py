"""The time offset t_d as a filter state (docs/design.md 3.9): the block and its prior, the visual
pose advanced by it, no state when its sigma is 0, carried across a drop of the augmented states,
and estimated through the whole pipeline from VO stamps shifted by a known offset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from uavpose.aiding.counts import StreamCounts, fuse_or_refuse
from uavpose.aiding.time_offset import BLOCK, TimeOffset
from uavpose.config import Config, VisionConfig
from uavpose.filter.eskf import Eskf, NominalState
from uavpose.geometry import make_pose, quat_to_rot, rot_to_quat, rpy_to_rot
from uavpose.models.visual_pose import visual_pose_model
from uavpose.pipeline import run_pipeline
from uavpose.sim.config import noise_free
from uavpose.sim.scenarios import default_config, simulate

T_BC = make_pose(rpy_to_rot(np.radians([-110.0, 0.0, -90.0])), np.array([0.1, 0.0, -0.03]))


def _filter() -> Eskf:
    x = NominalState(np.zeros(3), rot_to_quat(rpy_to_rot(np.radians([3.0, -2.0, 40.0]))), np.array([1.2, -0.4, 0.3]),
                     np.zeros(3), np.array([0.01, -0.02, 0.005]))
    P = np.diag(np.r_[np.full(3, 0.1), np.full(3, 1e-3), np.full(3, 0.01), np.full(3, 1e-4), np.full(3, 1e-6)])
    return Eskf(x, P, 0.0, np.array([0.3, -0.2, 0.6]), np.array([0.0, 0.0, 9.81]))


def _pose_of(kf: Eskf) -> tuple:
    """The white model's (r, H, R) of the camera pose the filter predicts (r = 0)."""
    R_WB = quat_to_rot(kf.x.q_WB)
    return visual_pose_model(kf.x, kf.x.p_WB + R_WB @ T_BC[:3, 3], R_WB @ T_BC[:3, :3], T_BC, 0.05, 0.02)


def _camera_rates(kf: Eskf) -> tuple[np.ndarray, np.ndarray]:
    """``v_WC`` and ``omega_C`` of the filter's state and gyro sample (docs/design.md 3.9)."""
    R_WB = quat_to_rot(kf.x.q_WB)
    w_B = kf.gyro_rad_s - kf.x.b_g
    return kf.x.v_WB + R_WB @ np.cross(w_B, T_BC[:3, 3]), T_BC[:3, :3].T @ w_B


def test_the_block_has_its_prior_and_its_column_in_h() -> None:
    kf = _filter()
    to = TimeOffset(VisionConfig(time_offset_s=0.01, time_offset_sigma_s=0.03), T_BC)
    to.add(kf)
    to.add(kf)  # once
    sl = kf.aug_slice(BLOCK)
    assert kf.P.shape == (16, 16) and sl == slice(15, 16)
    assert kf.aug_x[BLOCK][0] == 0.01 and kf.P[15, 15] == pytest.approx(0.03**2)
    assert not kf.P[15, :15].any()
    r, H, _ = to.shifted(kf, _pose_of(kf))
    v_WC, w_C = _camera_rates(kf)
    assert H.shape == (6, 16) and np.allclose(H[:, 15], np.r_[v_WC, w_C], rtol=0, atol=1e-12)
    # the prediction advanced by 10 ms of motion: r = -[v_WC; omega_C] t_d (exact from r = 0)
    assert np.allclose(r, -0.01 * np.r_[v_WC, w_C], rtol=0, atol=1e-12) and np.abs(r).max() > 1e-3


def test_an_accepted_pose_moves_t_d_and_is_logged() -> None:
    kf = _filter()
    to = TimeOffset(VisionConfig(), T_BC)
    to.add(kf)
    r, H, R = to.shifted(kf, _pose_of(kf))
    rec = fuse_or_refuse(kf, (r + H[:, 15] * 0.02, H, R), "visual_pose", StreamCounts())  # a pose 20 ms ahead
    to.record(kf, 1.5, rec)
    (t, value, sigma), = to.log
    assert t == 1.5 and rec.accepted and 0.0 < value < 0.02 and sigma < 0.05
    assert (value, sigma) == (to.value_s, to.sigma_s)


def test_sigma_zero_is_no_state_and_a_fixed_shift() -> None:
    kf = _filter()
    fixed = TimeOffset(VisionConfig(time_offset_s=0.02, time_offset_sigma_s=0.0), T_BC)
    fixed.add(kf)
    assert kf.P.shape == (15, 15) and BLOCK not in kf.aug_x
    r, H, _ = fixed.shifted(kf, _pose_of(kf))
    assert H.shape == (6, 15) and np.allclose(r, -0.02 * np.r_[_camera_rates(kf)], rtol=0, atol=1e-12)
    fixed.record(kf, 1.0, None)
    assert fixed.log == []


def test_after_a_drop_the_block_comes_back_with_its_estimate() -> None:
    kf = _filter()
    to = TimeOffset(VisionConfig(), T_BC)
    to.add(kf)
    r, H, R = to.shifted(kf, _pose_of(kf))
    to.record(kf, 1.0, kf.update(r + H[:, 15] * 0.03, H, R, "visual_pose"))
    kf.drop_augmented()
    to.add(kf)
    assert kf.aug_x[BLOCK][0] == to.value_s and np.sqrt(kf.P[15, 15]) == pytest.approx(to.sigma_s)
    assert to.sigma_s < 0.05


def test_config_refuses_a_bad_offset() -> None:
    from uavpose.errors import ConfigError

    with pytest.raises(ConfigError, match="time_offset_sigma_s"):
        VisionConfig(time_offset_sigma_s=-0.01)
    with pytest.raises(ConfigError, match="time_offset_s"):
        VisionConfig(time_offset_s=float("nan"))


@pytest.mark.slow
@pytest.mark.parametrize("t_d", [0.04, -0.025])
def test_the_pipeline_finds_a_simulated_offset(t_d: float) -> None:
    """Noise-free short flight, the VO stamped t_d early or late, the frame (lambda, T_WV) known
    and the VO trusted to 1 cm, 0.2 deg: t_d within 1 ms, and the filter says so."""
    sim = noise_free(default_config("short-flight"))
    ds = simulate("short-flight", 0, dataclasses.replace(sim, vo=dataclasses.replace(sim.vo, time_offset_s=t_d)))
    cfg = Config(vision=VisionConfig(sigma_p_m=0.01, sigma_theta_rad=np.radians(0.2)))
    res = run_pipeline(ds, cfg, fixed_vo_frame=(ds.meta["scale_truth"], np.array(ds.meta["T_WV_truth"])))
    t, value, sigma = res.time_offset[-1]
    assert abs(value - t_d) < 1e-3 and sigma < 1e-3, (value, sigma)
    assert len(res.time_offset) == res.counts["vo"].used
    assert res.time_offset[0][2] > 10 * sigma  # it was learnt, not given
