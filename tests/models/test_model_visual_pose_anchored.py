"""The anchored visual pose's compiled form against the readable model: the same residual, H and
R to 1e-12 on random states, for every option (slow error in the map or the camera, the
along-track error a state or white, hovering)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from uavpose.geometry import quat_normalize, so3_exp
from uavpose.filter.eskf import NominalState
from uavpose.models.visual_pose_anchored import (
    AlongTrack,
    AnchoredPoseOptions,
    anchored_visual_pose_model,
    anchored_visual_pose_model_compiled,
)


def _layout(rng: np.random.Generator, slow_order: int, track: bool):
    sizes = {"theta_WV": 3, "p_WC0": 3, "vo_slow": 3 * slow_order}
    if track:
        sizes["vo_track"] = 2
    sizes.update({"vo_drift_C": 3, "vo_scale_path": 4, "vo_drift_W": 3, "lambda": 1})
    start, slices, values = 15, {}, {}
    for name, k in sizes.items():
        slices[name] = slice(start, start + k)
        start += k
        values[name] = 0.05 * rng.normal(size=k)
    values["theta_WV"] = so3_exp(rng.normal(size=3))
    values["p_WC0"] = rng.normal(size=3)
    values["lambda"] = np.array([rng.uniform(0.5, 20.0)])
    return values, slices.__getitem__, start


@pytest.mark.parametrize("slow_in_map, track_state, hovering", list(itertools.product([False, True], repeat=3)))
def test_compiled_anchored_pose_equals_the_model(slow_in_map: bool, track_state: bool, hovering: bool) -> None:
    rng = np.random.default_rng(7 + 4 * slow_in_map + 2 * track_state + hovering)
    opts = AnchoredPoseOptions(slow_in_map, track_state, (0.01, 0.02, 0.03), (0.001, 0.002, 0.003), 0.2, 1.5)
    for _ in range(5):
        aug_x, aug_slice, n = _layout(rng, int(rng.integers(1, 3)), track_state)
        x = NominalState(rng.normal(size=3), quat_normalize(rng.normal(size=4)), rng.normal(size=3),
                         np.zeros(3), np.zeros(3))
        T_BC = np.eye(4)
        T_BC[:3, :3], T_BC[:3, 3] = so3_exp(rng.normal(size=3)), 0.1 * rng.normal(size=3)
        u = np.r_[quat_normalize(rng.normal(size=4))[:2], 0.0]
        track = None if hovering or track_state else AlongTrack(u / np.linalg.norm(u), rng.uniform(0.1, 3.0), 1e-3)
        args = (x, aug_x, aug_slice, n, rng.normal(size=3), so3_exp(rng.normal(size=3)), rng.normal(size=3), T_BC,
                opts, track)
        for a, b in zip(anchored_visual_pose_model(*args), anchored_visual_pose_model_compiled(*args)):
            assert a.shape == b.shape
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))


@pytest.mark.parametrize("with_scale", [False, True])
def test_without_the_vo_error_blocks_compiled_equals_the_model_and_attitude_needs_no_scale(with_scale: bool) -> None:
    """The white model's states (theta_WV, p_WC0, lambda once its prior is known; vision.scale_mode
    "state"): absent blocks count as zero, and without lambda the attitude rows are those with
    any lambda, with no lambda column (the VO's rotation does not depend on the scale)."""
    rng = np.random.default_rng(3 + with_scale)
    opts = AnchoredPoseOptions(False, False, (0.05,) * 3, (0.02,) * 3, 0.0, 1.5)
    values, slices, n = _layout(rng, 2, False)
    keep = ("theta_WV", "p_WC0") + (("lambda",) if with_scale else ())
    start, sl, aug_x = 15, {}, {}
    for k in keep:
        sl[k] = slice(start, start + len(np.atleast_1d(values[k]).ravel()) if k != "theta_WV" else start + 3)
        start = sl[k].stop
        aug_x[k] = values[k]
    x = NominalState(rng.normal(size=3), quat_normalize(rng.normal(size=4)), rng.normal(size=3), np.zeros(3), np.zeros(3))
    T_BC = np.eye(4)
    T_BC[:3, :3], T_BC[:3, 3] = so3_exp(rng.normal(size=3)), 0.1 * rng.normal(size=3)
    args = (x, aug_x, sl.__getitem__, start, rng.normal(size=3), so3_exp(rng.normal(size=3)), rng.normal(size=3), T_BC,
            opts, None)
    r, H, R = anchored_visual_pose_model(*args)
    for a, b in zip((r, H, R), anchored_visual_pose_model_compiled(*args)):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))
    assert H.shape == (6, start) and np.allclose(R, np.diag([0.05**2] * 3 + [0.02**2] * 3))
    if with_scale:
        assert np.abs(H[3:6, sl["lambda"]]).max() == 0.0 and np.abs(H[0:3, sl["lambda"]]).max() > 0.0
        no_scale = {k: v for k, v in aug_x.items() if k != "lambda"}
        r0, H0, _ = anchored_visual_pose_model(x, no_scale, sl.__getitem__, start, *args[4:])
        np.testing.assert_allclose(r0[3:6], r[3:6], atol=1e-12)
        np.testing.assert_allclose(H0[3:6], H[3:6], atol=1e-12)
