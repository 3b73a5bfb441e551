"""Shared helpers of the VO tests: Umeyama Sim(3) alignment and rendered sequences."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uavpose.geometry import make_pose, rpy_to_rot

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"

# camera looking along +x (C x = W -y, C y = W -z), then pitched down about C x by ``tilt_deg``
R_W_CH = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def umeyama(x: np.ndarray, y: np.ndarray, with_scale: bool = True) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) minimising |y - (s R x + t)|^2 over rows (Umeyama 1991)."""
    mx, my = x.mean(0), y.mean(0)
    xc, yc = x - mx, y - my
    U, d, Vt = np.linalg.svd(yc.T @ xc / len(x))
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = float(np.trace(np.diag(d) @ S) / ((xc**2).sum() / len(x))) if with_scale else 1.0
    return s, R, my - s * R @ mx


def camera_path(n: int, step_m: float = 0.04, yaw_rate_deg: float = 0.3, height_m: float = 4.0,
                tilt_deg: float = 50.0, wobble: float = 1.0) -> list[np.ndarray]:
    """T_WC of a camera flying along +x at ``height_m``, gently yawing and (``wobble``) rolling."""
    R_W_C0 = R_W_CH @ rpy_to_rot(np.array([-np.radians(tilt_deg), 0, 0]))
    out = []
    for k in range(n):
        yaw = np.radians(yaw_rate_deg * k)
        R = rpy_to_rot(np.array([wobble * 0.02 * np.sin(0.2 * k), wobble * 0.015 * np.cos(0.15 * k), yaw]))
        p = np.array([-6.0 + step_m * k, 0.3 * np.sin(0.05 * k), height_m + 0.2 * np.sin(0.07 * k)])
        out.append(make_pose(R @ R_W_C0, p))
    return out


def rendered_pair(seed: int, motion_C0: np.ndarray):
    """Two rendered frames' features, the second camera moved by ``motion_C0`` (in the first
    camera's frame) from the first pose of :func:`camera_path`, and both poses."""
    from uavpose.sim.render import default_camera, make_world, render_frame
    from uavpose.vo.camera import Camera
    from uavpose.vo.config import VoConfig
    from uavpose.vo.features import OrbExtractor

    cam = default_camera()
    extract = OrbExtractor(Camera.from_model(cam), VoConfig())
    world = make_world(seed, n_boxes=25, box_area_m=14, box_height_m=(0.3, 1.5))
    rng = np.random.default_rng(seed)
    T0 = camera_path(1)[0]
    T1 = T0 @ motion_C0
    return extract.extract(render_frame(T0, cam, world, rng)), extract.extract(render_frame(T1, cam, world, rng)), T0, T1
