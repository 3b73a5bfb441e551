"""T_WV of the VO frame (DESIGN.md section 7)."""

import numpy as np
from scipy.spatial.transform import Rotation

from uavpose.aiding.vo_frame import R_WV_from_frame, VoAnchor
from uavpose.geometry import make_pose


def _scene(seed=0):
    rng = np.random.default_rng(seed)
    R_WV = Rotation.random(random_state=rng).as_matrix()
    p_WV = rng.normal(size=3)
    T_BC = make_pose(Rotation.random(random_state=rng).as_matrix(), rng.normal(size=3) * 0.1)
    return rng, R_WV, p_WV, T_BC


def test_anchor_maps_vo_poses_onto_the_world_poses():
    rng, R_WV, p_WV, T_BC = _scene()
    lam = 18.265
    # a camera pose in W and its VO view: p_VC = R_WV^T (p_WC - p_WV) / lambda
    R_WC = Rotation.random(random_state=rng).as_matrix()
    p_WC = rng.normal(size=3) * 10
    R_VC, p_VC = R_WV.T @ R_WC, R_WV.T @ (p_WC - p_WV) / lam
    R_WB = R_WC @ T_BC[:3, :3].T
    p_WB = p_WC - R_WB @ T_BC[:3, 3]
    anchor = VoAnchor.at_frame(R_WB, p_WB, T_BC, p_VC, R_WV_from_frame(R_WB, T_BC[:3, :3], R_VC), 0)
    T = anchor.T_WV(lam)
    assert np.allclose(T[:3, :3], R_WV, atol=1e-12)
    assert np.allclose(T[:3, 3], p_WV, atol=1e-9)


def test_changed_scale_keeps_the_anchor_frame_fixed():
    rng, R_WV, p_WV, T_BC = _scene(1)
    anchor = VoAnchor(R_WV, p_WC_k0=np.array([1.0, 2.0, 3.0]), p_VC_k0=np.array([0.1, -0.2, 0.05]), segment=0)
    for lam in (10.0, 18.0, 25.0):
        T = anchor.T_WV(lam)
        p_WC_k0 = T[:3, :3] @ (lam * anchor.p_VC_k0) + T[:3, 3]
        assert np.allclose(p_WC_k0, anchor.p_WC_k0)
