"""alignment.align: posyaw recovers a known offset, origin alignment, the ATE ordering property."""

from __future__ import annotations

import numpy as np
import pytest
from eval_helpers import synthetic_trajectory
from hypothesis import given, settings
from hypothesis import strategies as st

from uavpose.errors import InputError
from uavpose.eval.alignment import Alignment, align
from uavpose.eval.metrics import ate
from uavpose.io.trajectory import Trajectory
from uavpose.geometry import make_pose, pose_inv, quat_to_rot, rot_to_quat, so3_exp


def rz(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def transformed(traj: Trajectory, r: np.ndarray, t: np.ndarray, s: float = 1.0) -> Trajectory:
    return Alignment("test", r, t, s).apply(traj)


class TestPosYaw:
    @pytest.mark.parametrize("yaw", [0.3, -2.9, np.pi - 1e-3])
    def test_recovers_known_yaw_and_translation(self, yaw):
        gt = synthetic_trajectory(seed=1)
        t_off = np.array([3.0, -1.5, 0.7])
        # est = inverse offset applied to truth, so aligning est must give back (Rz(yaw), t_off)
        est = transformed(gt, rz(yaw).T, -rz(yaw).T @ t_off)
        aligned, a = align(est, gt, "posyaw")
        np.testing.assert_allclose(a.R, rz(yaw), atol=1e-12)
        np.testing.assert_allclose(a.t, t_off, atol=1e-12)
        assert a.s == 1.0
        np.testing.assert_allclose(aligned.p, gt.p, atol=1e-12)
        assert ate(aligned, gt)["rot_deg"]["max"] < 1e-6

    def test_rotation_is_about_z_only(self):
        gt = synthetic_trajectory(seed=2)
        est = transformed(gt, so3_exp(np.array([0.2, -0.1, 0.5])), np.array([1.0, 2.0, 3.0]))
        _, a = align(est, gt, "posyaw")
        np.testing.assert_allclose(a.R[2], [0.0, 0.0, 1.0], atol=1e-15)
        np.testing.assert_allclose(a.R[:, 2], [0.0, 0.0, 1.0], atol=1e-15)

    def test_vertical_line_is_refused(self):
        t = np.arange(10.0)
        q = np.tile([1.0, 0.0, 0.0, 0.0], (10, 1))
        line = Trajectory(t, np.column_stack([np.zeros(10), np.zeros(10), t]), q)
        with pytest.raises(InputError, match="yaw not observable"):
            align(line, line, "posyaw")


class TestOrigin:
    def test_first_poses_coincide_and_rigid_offset_vanishes(self):
        gt = synthetic_trajectory(seed=3)
        t_off = make_pose(so3_exp(np.array([0.4, -0.7, 1.9])), np.array([-2.0, 5.0, 1.0]))
        est = transformed(gt, t_off[:3, :3], t_off[:3, 3])
        aligned, a = align(est, gt, "origin")
        np.testing.assert_allclose(a.matrix(), pose_inv(t_off), atol=1e-12)
        np.testing.assert_allclose(aligned.p, gt.p, atol=1e-12)
        assert ate(aligned, gt)["rot_deg"]["max"] < 1e-6

    def test_product_order_is_gt0_times_inverse_est0(self):
        # evo #195: T_align must be T_gt0 inv(T_est0), not inv(T_est0) T_gt0
        gt = synthetic_trajectory(seed=4)
        rng = np.random.default_rng(4)
        est = transformed(gt, so3_exp(rng.normal(size=3)), rng.normal(size=3) * 3)
        _, a = align(est, gt, "origin")
        t_est0 = make_pose(quat_to_rot(est.q_wxyz[0]), est.p[0])
        t_gt0 = make_pose(quat_to_rot(gt.q_wxyz[0]), gt.p[0])
        np.testing.assert_allclose(a.matrix(), t_gt0 @ pose_inv(t_est0), atol=1e-12)
        np.testing.assert_allclose(a.matrix() @ t_est0, t_gt0, atol=1e-12)
        assert not np.allclose(a.matrix(), pose_inv(t_est0) @ t_gt0, atol=1e-3)


def test_none_is_identity():
    gt = synthetic_trajectory(seed=5)
    aligned, a = align(gt, gt, "none")
    np.testing.assert_array_equal(a.matrix(), np.eye(4))
    np.testing.assert_allclose(aligned.p, gt.p, atol=0)


def test_sim3_recovers_scale():
    gt = synthetic_trajectory(seed=6)
    est = transformed(gt, so3_exp(np.array([0.1, 0.2, 0.3])), np.array([1.0, 0.0, -1.0]), s=1.0 / 18.265)
    aligned, a = align(est, gt, "sim3")
    assert a.s == pytest.approx(18.265, rel=1e-12)
    np.testing.assert_allclose(aligned.p, gt.p, atol=1e-10)


def test_errors_name_the_problem():
    gt = synthetic_trajectory(seed=7)
    with pytest.raises(InputError, match="unknown method"):
        align(gt, gt, "affine")
    with pytest.raises(InputError, match="associated first"):
        align(gt, gt.subset(slice(0, 10)), "se3")


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    noise=st.floats(0.0, 0.5),
    scale=st.floats(0.2, 5.0),
    n=st.integers(20, 200),
)
def test_ate_ordering_posyaw_se3_sim3(seed, noise, scale, n):
    """More freedom never fits worse: ATE(posyaw) >= ATE(SE3) >= ATE(Sim3)."""
    rng = np.random.default_rng(seed)
    gt = synthetic_trajectory(n=n, seed=seed % 1000)
    est = transformed(gt, so3_exp(rng.normal(size=3)), rng.normal(size=3) * 5, s=scale)
    est = Trajectory(est.t_s, est.p + rng.normal(scale=noise, size=est.p.shape), est.q_wxyz)
    rmse = {m: ate(align(est, gt, m)[0], gt)["trans"]["rmse"] for m in ("posyaw", "se3", "sim3")}
    tol = 1e-9 * (1.0 + rmse["posyaw"])
    assert rmse["posyaw"] >= rmse["se3"] - tol
    assert rmse["se3"] >= rmse["sim3"] - tol


def test_alignment_apply_uses_hamilton_left_product():
    gt = synthetic_trajectory(n=5, seed=8)
    r = so3_exp(np.array([0.3, -0.2, 0.9]))
    out = transformed(gt, r, np.zeros(3))
    for k in range(len(gt)):
        np.testing.assert_allclose(quat_to_rot(out.q_wxyz[k]), r @ quat_to_rot(gt.q_wxyz[k]), atol=1e-12)
    assert rot_to_quat(r).shape == (4,)
