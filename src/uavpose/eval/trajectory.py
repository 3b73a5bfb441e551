"""Trajectories as evaluation sees them (docs/design.md sections 2 and 10).

The type is :class:`uavpose.io.trajectory.Trajectory` (body poses in W: ``t_s`` (N,) seconds, ``p``
(N, 3) metres ``p_WB``, ``q_wxyz`` (N, 4) Hamilton ``q_WB``; read-only, validated). Evaluation
compares stamps across files, so it works on absolute seconds, as evo does: :func:`as_trajectory`
turns a trajectory with an epoch ``t0_ns`` into one without, and accepts any object with ``t_s``,
``p`` and ``q_wxyz``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz
from ..io.trajectory import Trajectory, read_trajectory


def as_trajectory(obj: Any) -> Trajectory:
    """``obj`` as a :class:`Trajectory` without epoch: itself, or any object with ``t_s``, ``p``, ``q_wxyz``.

    An object with an epoch ``t0_ns`` (a trajectory read from a file, whose ``t_s`` count from
    that file's own first stamp) gets absolute seconds ``t0_ns/1e9 + t_s``, so two files on the
    same clock associate correctly.
    """
    if isinstance(obj, Trajectory) and obj.t0_ns is None:
        return obj
    try:
        t0_ns = getattr(obj, "t0_ns", None)
        t_s = np.asarray(obj.t_s, dtype=float) + (t0_ns / 1e9 if t0_ns is not None else 0.0)
        return Trajectory(t_s, obj.p, obj.q_wxyz)
    except AttributeError as e:
        raise InputError(f"not a trajectory (needs t_s, p, q_wxyz): {type(obj).__name__}") from e


def load_trajectory(path: str | Path) -> Trajectory:
    """Read any format ``uavpose.io.trajectory.read_trajectory`` knows (TUM, ORB-SLAM3, KITTI,
    EuRoC csv), stamps in absolute seconds of the file's clock."""
    return as_trajectory(read_trajectory(path))


def path_lengths(p: np.ndarray) -> np.ndarray:
    """Accumulated travelled distance [m] at each position, starting at 0, (N,)."""
    steps = np.linalg.norm(np.diff(np.asarray(p, dtype=float), axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def read_tum(path: str | Path) -> Trajectory:
    """Read a TUM file ``t x y z qx qy qz qw`` (``#`` comments) into a :class:`Trajectory`.

    A minimal reader for evaluation; ``uavpose.io`` has the full one.
    """
    path = Path(path)
    try:
        data = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read TUM trajectory ({e})") from e
    if data.shape[0] == 0 or data.shape[1] != 8:
        raise InputError(f"{path}: expected 8 columns 't x y z qx qy qz qw', got shape {data.shape}")
    try:
        return Trajectory(data[:, 0], data[:, 1:4], quat_xyzw_to_wxyz(data[:, 4:8]))
    except InputError as e:
        raise InputError(f"{path}: {e}") from e


def format_tum(traj: Trajectory) -> str:
    """TUM text of a trajectory (``t x y z qx qy qz qw``), 9 decimals."""
    rows = np.column_stack([traj.t_s, traj.p, quat_wxyz_to_xyzw(traj.q_wxyz)])
    lines = [" ".join(f"{v:.9f}" for v in row) for row in rows]
    return "# t x y z qx qy qz qw\n" + "\n".join(lines) + "\n"
