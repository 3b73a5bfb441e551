"""The VO on real recordings (../shared/data): KITTI 00, EuRoC MH_01 hand-held, V1_01 still frames.

The front end's accuracy on real frames. Skipped when the data folder is absent.
"""

import numpy as np
import pytest
import yaml

from uavpose.geometry import quat_xyzw_to_wxyz, quats_to_rots, so3_log
from uavpose.vo import run_vo_folder

from .vo_helpers import DATA, umeyama

pytestmark = [pytest.mark.data]


def _need(path):
    if not path.exists():
        pytest.skip(f"real data not found: {path}")
    return path


@pytest.mark.slow
def test_kitti_00_first_200_frames_ate_below_2_percent(tmp_path):
    root = _need(DATA / "kitti_00")
    summary = run_vo_folder(root / "image_0", tmp_path)  # calib.txt and times.txt beside image_0
    est = np.loadtxt(tmp_path / "vo.tum")
    gt = np.loadtxt(root / "poses" / "00.txt").reshape(-1, 3, 4)
    times = np.loadtxt(root / "times.txt")
    idx = np.searchsorted(times, est[:, 0] - 1e-6)
    assert np.abs(times[idx] - est[:, 0]).max() < 1e-6
    assert summary["tracked"] >= 190 and summary["segments"] == 1
    P, G = est[:, 1:4], gt[idx, :, 3]
    s, R, t = umeyama(P, G)
    ate = np.sqrt(np.mean(np.sum((s * P @ R.T + t - G) ** 2, axis=1)))
    path = np.linalg.norm(np.diff(gt[:, :, 3], axis=0), axis=1).sum()
    assert ate <= 0.02 * path, f"ATE {ate:.2f} m over {path:.1f} m"


@pytest.mark.slow
def test_euroc_mh01_handheld_tracked_and_rotation_error(tmp_path):
    root = _need(DATA / "euroc_MH_01")
    summary = run_vo_folder(root / "mav0", tmp_path)
    assert summary["frames_read"] == 280
    n_after_init = summary["frames_read"] - summary["not_initialized"]
    assert summary["tracked"] >= 0.9 * n_after_init
    est = np.loadtxt(tmp_path / "vo.tum")
    gt = np.loadtxt(root / "groundtruth_alternatives" / "openvins_MH_01_easy_original_tum_stretch.txt")
    T_BS = np.array(yaml.safe_load((root / "mav0" / "cam0" / "sensor.yaml").read_text())["T_BS"]["data"]).reshape(4, 4)
    j = np.clip(np.searchsorted(gt[:, 0], est[:, 0]), 1, len(gt) - 1)
    j -= np.abs(gt[j - 1, 0] - est[:, 0]) < np.abs(gt[j, 0] - est[:, 0])
    assert np.abs(gt[j, 0] - est[:, 0]).max() < 0.003
    R_WC = quats_to_rots(quat_xyzw_to_wxyz(gt[j, 4:8])) @ T_BS[:3, :3]  # camera = body * T_BS
    R_VC = quats_to_rots(quat_xyzw_to_wxyz(est[:, 4:8]))
    errors = []
    for a in range(len(est)):
        b = np.searchsorted(est[:, 0], est[a, 0] + 0.15 - 0.01)  # 3 frames later at 20 Hz
        if b < len(est) and abs(est[b, 0] - est[a, 0] - 0.15) < 0.01:
            d_est = R_VC[a].T @ R_VC[b]
            d_gt = R_WC[a].T @ R_WC[b]
            errors.append(np.degrees(np.linalg.norm(so3_log(d_est.T @ d_gt))))
    assert len(errors) >= 200
    assert np.median(errors) <= 0.5, f"median relative rotation error {np.median(errors):.3f} deg"


def test_euroc_v101_still_frames_do_not_initialize(tmp_path):
    root = _need(DATA / "euroc_V1_01")
    summary = run_vo_folder(root / "mav0", tmp_path)
    assert summary["frames_read"] == 10
    assert summary["not_initialized"] == 10 and summary["tracked"] == 0 and summary["segments"] == 0
    lines = [s for s in (tmp_path / "vo.tum").read_text().splitlines() if s and not s.startswith("#")]
    assert lines == []
