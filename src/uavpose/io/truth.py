"""Ground truth of a real recording: read from a trajectory file, and its poses between samples."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..dataset import Truth
from ..errors import InputError
from ..geometry import quat_wxyz_to_xyzw
from .trajectory import read_trajectory


def truth_from_file(path: str | Path, t0_ns: int) -> Truth:
    """A ground-truth file (TUM / EuRoC csv / ORB-SLAM3 / KITTI with times) as a :class:`Truth`
    on the dataset's clock ``t0_ns``."""
    traj = read_trajectory(path)
    if traj.t0_ns is None:
        raise InputError(f"{path}: ground truth without time stamps (a KITTI file needs its times file)")
    traj = traj.with_epoch(t0_ns)
    try:
        return Truth(traj.t_s, traj.p, traj.q_wxyz, traj.v, traj.b_a, traj.b_g)
    except InputError as e:
        raise InputError(f"{path}: {e}") from e


def interpolate_poses(truth: Truth, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``p_WB`` (N, 3) linear and ``R_WB`` (N, 3, 3) by slerp at ``t_s`` (inside the truth's span)."""
    t_s = np.asarray(t_s, dtype=float)
    if len(truth) < 2 or t_s.min() < truth.t_s[0] or t_s.max() > truth.t_s[-1]:
        raise InputError(f"truth: {len(truth)} poses over [{truth.t_s[0]:.3f}, {truth.t_s[-1]:.3f}] s do not "
                         f"cover [{t_s.min():.3f}, {t_s.max():.3f}] s")
    p = np.column_stack([np.interp(t_s, truth.t_s, truth.p_WB[:, k]) for k in range(3)])
    R = Slerp(truth.t_s, Rotation.from_quat(quat_wxyz_to_xyzw(truth.q_WB)))(t_s).as_matrix()
    return p, R


__all__ = ["interpolate_poses", "truth_from_file"]
