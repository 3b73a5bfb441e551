"""Association, SE(3)/Sim(3) alignment, ATE and RPE against evo 1.38 on real EuRoC V1_01 peers."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from evo.core import metrics as evo_metrics
from evo.core import sync as evo_sync
from evo.core.trajectory import PoseTrajectory3D
from evo.core.units import Unit

from uavpose.eval.alignment import align
from uavpose.eval.association import associate, associate_trajectories
from uavpose.eval.metrics import ate, rpe
from uavpose.eval.trajectory import read_tum
from uavpose.io.trajectory import Trajectory

from eval_helpers import PEERS, peer_path

pytestmark = pytest.mark.data
TOL_M = 1e-6
TOL_DEG = 1e-6


def to_evo(traj: Trajectory) -> PoseTrajectory3D:
    return PoseTrajectory3D(np.array(traj.p), np.array(traj.q_wxyz), np.array(traj.t_s))


def evo_stats(metric, data) -> dict:
    metric.process_data(data)
    return metric.get_all_statistics()


def assert_stats(ours: dict, theirs: dict, tol: float) -> None:
    for key in ("rmse", "mean", "median", "std", "min", "max"):
        assert abs(ours[key] - theirs[key]) <= tol, (key, ours[key], theirs[key])


@pytest.fixture(scope="module", params=PEERS)
def pair(request, euroc_gt):
    est = read_tum(peer_path(request.param))
    return request.param, est, euroc_gt


@pytest.mark.parametrize("offset_s", [0.0, 0.003])
def test_association_matches_evo(pair, offset_s):
    _, est, gt = pair
    i_est, i_gt = associate(est.t_s, gt.t_s, max_gap_s=0.01, offset_s=offset_s)
    ref_sync, est_sync = evo_sync.associate_trajectories(to_evo(gt), to_evo(est), max_diff=0.01, offset_2=offset_s)
    np.testing.assert_array_equal(est.t_s[i_est], est_sync.timestamps)
    np.testing.assert_array_equal(gt.t_s[i_gt], ref_sync.timestamps)


def test_association_matches_evo_when_truth_is_shorter(pair):
    _, est, gt = pair
    gt_short = gt.subset(slice(0, None, 37))
    i_est, i_gt = associate(est.t_s, gt_short.t_s, max_gap_s=0.02)
    ref_sync, est_sync = evo_sync.associate_trajectories(to_evo(gt_short), to_evo(est), max_diff=0.02)
    np.testing.assert_array_equal(est.t_s[i_est], est_sync.timestamps)
    np.testing.assert_array_equal(gt_short.t_s[i_gt], ref_sync.timestamps)


@pytest.mark.parametrize("method", ["se3", "sim3"])
def test_alignment_and_ate_match_evo(pair, method):
    _, est, gt = pair
    est_a, gt_a = associate_trajectories(est, gt, max_gap_s=0.01)
    ours, alignment = align(est_a, gt_a, method)

    ref_e, est_e = evo_sync.associate_trajectories(to_evo(gt), to_evo(est), max_diff=0.01)
    est_e = copy.deepcopy(est_e)
    r, t, s = est_e.align(ref_e, correct_scale=method == "sim3")
    np.testing.assert_allclose(alignment.R, r, atol=1e-9)
    np.testing.assert_allclose(alignment.t, t, atol=1e-9)
    assert abs(alignment.s - s) < 1e-9
    np.testing.assert_allclose(ours.p, est_e.positions_xyz, atol=TOL_M)

    result = ate(ours, gt_a)
    assert_stats(result["trans"], evo_stats(evo_metrics.APE(evo_metrics.PoseRelation.translation_part), (ref_e, est_e)), TOL_M)
    assert_stats(result["rot_deg"], evo_stats(evo_metrics.APE(evo_metrics.PoseRelation.rotation_angle_deg), (ref_e, est_e)), TOL_DEG)


RPE_CASES = [
    (1, Unit.frames, False),
    (10, Unit.frames, True),
    (1.0, Unit.meters, False),
    (0.5, Unit.meters, True),
]


@pytest.mark.slow
@pytest.mark.parametrize("delta,unit,all_pairs", RPE_CASES)
@pytest.mark.parametrize("method", ["se3", "sim3"])
def test_rpe_matches_evo(pair, method, delta, unit, all_pairs):
    _, est, gt = pair
    est_a, gt_a = associate_trajectories(est, gt, max_gap_s=0.01)
    ours_aligned, _ = align(est_a, gt_a, method)
    ours_unit = "frames" if unit is Unit.frames else "m"
    ours = rpe(ours_aligned, gt_a, delta, ours_unit, all_pairs=all_pairs)

    ref_e, est_e = evo_sync.associate_trajectories(to_evo(gt), to_evo(est), max_diff=0.01)
    est_e = copy.deepcopy(est_e)
    est_e.align(ref_e, correct_scale=method == "sim3")
    kw = dict(delta=delta, delta_unit=unit, all_pairs=all_pairs, rel_delta_tol=0.1)
    trans = evo_stats(evo_metrics.RPE(evo_metrics.PoseRelation.translation_part, **kw), (ref_e, est_e))
    rot = evo_stats(evo_metrics.RPE(evo_metrics.PoseRelation.rotation_angle_deg, **kw), (ref_e, est_e))
    assert ours["n_pairs"] == len(evo_metrics.id_pairs_from_delta(est_e.poses_se3, delta, unit, 0.1, all_pairs))
    assert_stats(ours["trans"], trans, TOL_M)
    assert_stats(ours["rot_deg"], rot, TOL_DEG)


def test_inputs_are_not_modified(pair):
    _, est, gt = pair
    est_a, gt_a = associate_trajectories(est, gt, max_gap_s=0.01)
    before = [np.array(a) for a in (est_a.t_s, est_a.p, est_a.q_wxyz, gt_a.p)]
    for method in ("se3", "sim3", "posyaw", "origin"):
        align(est_a, gt_a, method)
    after = [est_a.t_s, est_a.p, est_a.q_wxyz, gt_a.p]
    for b, a in zip(before, after):
        np.testing.assert_array_equal(b, a)
    assert not est_a.p.flags.writeable
