"""Two-view map initialization on rendered frames (vo/init.py)."""

import numpy as np
import pytest

from uavpose.geometry import make_pose, rotation_angle_deg, rpy_to_rot
from uavpose.sim.render import default_camera
from uavpose.vo.camera import Camera
from uavpose.vo.config import VoConfig
from uavpose.vo.init import two_view

from .vo_helpers import rendered_pair

CAM = default_camera()
CFG = VoConfig()



@pytest.mark.slow
def test_recovers_relative_pose():
    """Sideways baselines of 0.3 and 0.6 m in three worlds: CheckRT may refuse a pair (it is
    conservative), but most initialize and every one that does has the true motion."""
    motion_rpy = np.radians([1.0, -2.0, 0.5])
    done = 0
    for seed in (5, 7, 9):
        for baseline_m in (0.3, 0.6):
            motion = make_pose(rpy_to_rot(motion_rpy), np.array([baseline_m, 0.05, 0.1]))
            f0, f1, T0, T1 = rendered_pair(seed, motion)
            res, _ = two_view(f0, f1, Camera.from_model(CAM).K, CFG)
            if res is None:
                continue
            done += 1
            T21 = np.linalg.inv(T1) @ T0
            t_true = T21[:3, 3] / np.linalg.norm(T21[:3, 3])
            assert rotation_angle_deg(res.T21[:3, :3], T21[:3, :3]) < 0.5
            assert np.degrees(np.arccos(np.clip(t_true @ res.T21[:3, 3], -1, 1))) < 3.0
            assert len(res.idx1) >= CFG.init_min_triangulated and res.parallax_deg >= CFG.init_min_parallax_deg
            assert (res.p_C1[:, 2] > 0).all()
    assert done >= 4


def test_still_views_do_not_initialize():
    f0, f1, _, _ = rendered_pair(5, np.eye(4))
    res, n_matches = two_view(f0, f1, Camera.from_model(CAM).K, CFG)
    assert res is None and n_matches >= CFG.init_min_matches


def test_pure_rotation_does_not_initialize():
    motion = make_pose(rpy_to_rot(np.radians([0.0, 4.0, 0.0])), np.zeros(3))
    f0, f1, _, _ = rendered_pair(7, motion)
    res, _ = two_view(f0, f1, Camera.from_model(CAM).K, CFG)
    assert res is None
