"""A minimal timed pose sequence for evaluation (DESIGN.md sections 2 and 10).

``Trajectory`` holds body poses in W: ``t_s`` (N,) seconds, ``p`` (N, 3) metres (``p_WB``) and
``q_wxyz`` (N, 4) Hamilton quaternions (``q_WB``). Field names match ``uavpose.io.trajectory``;
:func:`as_trajectory` accepts any object with these three attributes, so trajectories from the io
readers can be passed to every eval function unchanged.

Arrays are copied and made read-only at construction: eval functions are pure and cannot change a
trajectory given to them (evo's ``align`` changes its input in place; STYLE.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import quat_xyzw_to_wxyz, quats_to_rots, rots_to_quats
from ..io.trajectory import read_trajectory


def _frozen(a: np.ndarray, name: str, shape_tail: tuple[int, ...], n: int | None) -> np.ndarray:
    a = np.array(a, dtype=float, copy=True)
    if a.ndim != 1 + len(shape_tail) or a.shape[1:] != shape_tail or (n is not None and len(a) != n):
        want = ("N",) + shape_tail if n is None else (n,) + shape_tail
        raise InputError(f"trajectory.{name}: expected shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        row = int(np.argwhere(~np.isfinite(a))[0][0])
        raise InputError(f"trajectory.{name}: non-finite value at row {row}")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Body poses in W at times ``t_s`` (non-decreasing); quaternions Hamilton ``[w, x, y, z]``."""

    t_s: np.ndarray
    p: np.ndarray
    q_wxyz: np.ndarray

    def __post_init__(self) -> None:
        t = _frozen(self.t_s, "t_s", (), None)
        if (np.diff(t) < 0).any():
            row = int(np.argmax(np.diff(t) < 0)) + 1
            raise InputError(f"trajectory.t_s: time goes backwards at row {row}")
        q = _frozen(self.q_wxyz, "q_wxyz", (4,), len(t))
        norms = np.linalg.norm(q, axis=1)
        if (np.abs(norms - 1.0) > 1e-3).any():
            row = int(np.argmax(np.abs(norms - 1.0) > 1e-3))
            raise InputError(f"trajectory.q_wxyz: not a unit quaternion at row {row} (|q| = {norms[row]:.6f})")
        q = q / norms[:, None]
        q.setflags(write=False)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "p", _frozen(self.p, "p", (3,), len(t)))
        object.__setattr__(self, "q_wxyz", q)

    def __len__(self) -> int:
        return len(self.t_s)

    def rotations(self) -> np.ndarray:
        """``R_WB`` for every pose, (N, 3, 3)."""
        return quats_to_rots(self.q_wxyz)

    def poses(self) -> np.ndarray:
        """``T_WB`` for every pose, (N, 4, 4)."""
        t = np.zeros((len(self), 4, 4))
        t[:, :3, :3] = self.rotations()
        t[:, :3, 3] = self.p
        t[:, 3, 3] = 1.0
        return t

    def subset(self, idx: np.ndarray) -> Trajectory:
        """A new trajectory with the poses at ``idx`` (an index array or boolean mask)."""
        return Trajectory(self.t_s[idx], self.p[idx], self.q_wxyz[idx])


def from_rotations(t_s: np.ndarray, p: np.ndarray, r: np.ndarray) -> Trajectory:
    """Trajectory from positions and rotation matrices ``R_WB`` (N, 3, 3)."""
    return Trajectory(t_s, p, rots_to_quats(r))


def as_trajectory(obj: Any) -> Trajectory:
    """``obj`` as a :class:`Trajectory`: itself, or any object with ``t_s``, ``p``, ``q_wxyz``.

    An object with an epoch ``t0_ns`` (``uavpose.io.trajectory.Trajectory``, whose ``t_s`` count
    from each file's own first stamp) gets absolute seconds ``t0_ns/1e9 + t_s``, so two files
    on the same clock associate correctly.
    """
    if isinstance(obj, Trajectory):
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


def quats_mul(q_a: np.ndarray, q_b: np.ndarray) -> np.ndarray:
    """Row-wise Hamilton product ``q_a ⊗ q_b`` of ``[w, x, y, z]`` arrays, broadcasting (.., 4)."""
    a, b = np.asarray(q_a, dtype=float), np.asarray(q_b, dtype=float)
    w1, x1, y1, z1 = np.moveaxis(a, -1, 0)
    w2, x2, y2, z2 = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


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
    q = traj.q_wxyz
    rows = np.column_stack([traj.t_s, traj.p, q[:, 1:4], q[:, 0:1]])
    lines = [" ".join(f"{v:.9f}" for v in row) for row in rows]
    return "# t x y z qx qy qz qw\n" + "\n".join(lines) + "\n"
