"""compare / format_comparison: several estimates against one truth, JSON-ready."""

from __future__ import annotations

import json

import numpy as np
import pytest
from eval_helpers import GT_PATH, peer_path, synthetic_trajectory
from scipy.spatial.transform import Rotation

from uavpose.errors import InputError
from uavpose.eval.alignment import Alignment
from uavpose.eval.compare import compare, format_comparison
from uavpose.io.trajectory import Trajectory


def test_synthetic_offsets_vanish_after_se3_but_not_without_alignment():
    gt = synthetic_trajectory(seed=1)
    shifted = Alignment("t", np.eye(3), np.array([1.0, 0.0, 0.0]), 1.0).apply(gt)
    noisy = Trajectory(gt.t_s, gt.p + np.random.default_rng(1).normal(0, 0.1, gt.p.shape), gt.q_wxyz)
    res = compare([shifted, noisy], gt, align="se3", labels=["shifted", "noisy"])
    assert [r["label"] for r in res["rows"]] == ["shifted", "noisy"]
    assert res["rows"][0]["ate"]["trans"]["rmse"] < 1e-9
    assert 0.1 < res["rows"][1]["ate"]["trans"]["rmse"] < 0.25
    raw = compare([shifted], gt, align="none")
    assert raw["rows"][0]["ate"]["trans"]["rmse"] == pytest.approx(1.0)
    assert raw["rows"][0]["table2"]["x"]["max"] == pytest.approx(1.0)
    json.dumps(res)  # JSON-ready
    text = format_comparison(res)
    assert "shifted" in text and "noisy" in text and "ATE rmse" in text and "Table 2" in text


def test_label_count_must_match():
    gt = synthetic_trajectory(seed=2)
    with pytest.raises(InputError, match="labels"):
        compare([gt, gt], gt, labels=["one"])


@pytest.mark.data
def test_peer_files_by_path():
    if not GT_PATH.exists():
        pytest.skip(f"real data absent: {GT_PATH}")
    paths = [peer_path("orbslam2_stereo.tum"), peer_path("vinsmono_vio.tum")]
    res = compare(paths, GT_PATH, align="sim3")
    labels = [r["label"] for r in res["rows"]]
    assert labels == ["orbslam2_stereo", "vinsmono_vio"]
    # the data README's own rough check: Sim3 scale 1.004 / 0.987, ATE 0.087 / 0.123 m
    scales = [r["alignment"]["s"] for r in res["rows"]]
    ates = [r["ate"]["trans"]["rmse"] for r in res["rows"]]
    assert scales == pytest.approx([1.004, 0.987], abs=0.0006)
    assert ates == pytest.approx([0.087, 0.123], abs=0.0006)


# ---------------------------------------------------------------- camera poses against body truth

T_BC_FORWARD = np.array([[0.0, -0.34202014, 0.93969262, 0.1],  # the paper-outdoor camera: forward, 20 deg down
                         [-1.0, 0.0, 0.0, 0.0],
                         [0.0, -0.93969262, -0.34202014, -0.03],
                         [0.0, 0.0, 0.0, 1.0]])


def test_camera_poses_are_compared_with_the_truth_moved_to_the_camera():
    from uavpose.eval.compare import camera_trajectory

    gt = synthetic_trajectory(seed=3)
    cam = camera_trajectory(gt, T_BC_FORWARD)
    # a VO's output: camera poses in its own frame and units (scale 1/5, rotated, shifted)
    vo = Alignment("vo", Rotation.from_rotvec([0.1, -0.2, 0.7]).as_matrix(), np.array([2.0, -1.0, 0.5]), 0.2).apply(cam)
    res = compare([vo], gt, align="sim3", T_BC=T_BC_FORWARD)
    assert res["frame"] == "camera"
    assert res["rows"][0]["ate"]["trans"]["rmse"] < 1e-9
    assert res["rows"][0]["ate"]["rot_deg"]["rmse"] < 1e-6
    assert res["rows"][0]["alignment"]["s"] == pytest.approx(5.0)
    # compared as body poses, the lever arm turning with the body and the camera's rotation stay
    plain = compare([vo], gt, align="sim3")
    assert plain["frame"] == "body" and plain["rows"][0]["ate"]["rot_deg"]["rmse"] > 10.0


@pytest.mark.slow
@pytest.mark.data
def test_orbslam2_camera_poses_against_euroc_body_truth():
    """ORB-SLAM2 outputs cam0 poses (data README); with the truth moved to cam0 by its
    sensor.yaml, stereo ORB-SLAM2 on V1_01 is what it should be against OpenVINS's vicon2gt truth
    (measured ATE 1.05 cm, rotation 0.54 deg, Sim(3)). As body poses: ATE 0.087 m, rotation 85
    deg against EuRoC's original truth, whose own orientation is off by some degrees (OpenVINS's
    note in the data README; 5.9 deg with --camera)."""
    from eval_helpers import EUROC

    from uavpose.app.run import read_camera_extrinsic

    est = peer_path("orbslam2_stereo.tum")
    vicon2gt = EUROC / "groundtruth_alternatives" / "openvins_vicon2gt_V1_01_easy.csv"
    for need in (EUROC / "mav0" / "cam0" / "sensor.yaml", vicon2gt):
        if not need.exists():
            pytest.skip(f"real data absent: {need}")
    T_BC = read_camera_extrinsic(EUROC / "mav0")
    body = compare([est], GT_PATH, align="sim3")["rows"][0]["ate"]
    cam = compare([est], GT_PATH, align="sim3", T_BC=T_BC)["rows"][0]["ate"]
    assert cam["trans"]["rmse"] < 0.5 * body["trans"]["rmse"]
    assert cam["rot_deg"]["rmse"] < 10.0 < 80.0 < body["rot_deg"]["rmse"]
    best = compare([est], vicon2gt, align="sim3", T_BC=T_BC, max_gap_s=0.03)["rows"][0]
    assert best["n_matched"] > 2500
    assert best["ate"]["trans"]["rmse"] < 0.02 and best["ate"]["rot_deg"]["rmse"] < 1.0


def test_camera_trajectory_needs_a_4x4():
    from uavpose.eval.compare import camera_trajectory

    with pytest.raises(InputError, match="T_BC"):
        camera_trajectory(synthetic_trajectory(seed=3), np.eye(3))


def test_cli_eval_with_a_kalibr_camchain(tmp_path, capsys):
    from uavpose.cli import main
    from uavpose.dataset import CameraModel
    from uavpose.eval.compare import camera_trajectory
    from uavpose.io.kalibr import write_kalibr_camchain
    from uavpose.io.trajectory import write_tum

    gt = synthetic_trajectory(seed=4)
    cam = camera_trajectory(gt, T_BC_FORWARD)
    write_tum(Trajectory(gt.t_s, gt.p, gt.q_wxyz, 0), tmp_path / "gt.tum")
    write_tum(Trajectory(cam.t_s, cam.p, cam.q_wxyz, 0), tmp_path / "vo.tum")
    write_kalibr_camchain(CameraModel(752, 480, 458.0, 457.0, 367.0, 248.0), T_BC_FORWARD, tmp_path / "camchain.yaml")
    args = ["eval", str(tmp_path / "vo.tum"), "--gt", str(tmp_path / "gt.tum"), "--json", str(tmp_path / "r.json")]
    assert main(args + ["--camera", str(tmp_path / "camchain.yaml")]) == 0
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["frame"] == "camera" and r["rows"][0]["ate"]["trans"]["rmse"] < 1e-6
    capsys.readouterr()
    assert main(args + ["--camera", str(tmp_path / "missing.yaml")]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "missing.yaml" in err[0] and "Traceback" not in err[0]
