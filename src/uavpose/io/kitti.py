"""KITTI odometry files: ``poses/NN.txt`` (+ ``times.txt``) and ``calib.txt``.

Each pose line is ``T_0i`` = pose of camera frame i in camera frame 0, a 3x4 ``[R | t]`` row by row
(KITTI devkit readme). Line i of the times file (seconds) belongs to pose line i. A pose line that
is malformed (not 12 numbers, non-finite, ``R`` not a rotation to 1e-3) is skipped and counted; the
times file must be clean and as long as the pose file, or the pairing would be guesswork.
Without a times file ``t_s`` is the frame index and ``t0_ns`` is None. The poses become a
:class:`~uavpose.io.trajectory.Trajectory` in :mod:`uavpose.io.trajectory`; this module only parses.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..dataset import CameraModel
from ..errors import InputError
from .table import ReadReport, check_report, parse_ns

_ROT_TOL = 1e-3  # |R^T R - I| and |det R - 1| tolerated in a pose line [-]


def _data_lines(path: Path) -> list[tuple[int, str]]:
    try:
        text = path.read_bytes().decode("utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from e
    return [(i, s.strip()) for i, s in enumerate(text.splitlines(), start=1)
            if s.strip() and not s.strip().startswith("#")]


def find_times_file(poses_path: Path) -> Path | None:
    """``times.txt`` (or ``<stem>_times.txt``) beside the poses, in their parent, or sequences/<stem>/."""
    folder = poses_path.parent
    for cand in (folder / f"{poses_path.stem}_times.txt", folder / "times.txt",
                 folder.parent / "times.txt", folder.parent / "sequences" / poses_path.stem / "times.txt"):
        if cand.is_file() and cand.resolve() != poses_path.resolve():
            return cand
    return None


def read_times(path: str | Path) -> np.ndarray:
    """KITTI times file: one stamp [s] per line -> int64 ns (exact decimal parse). Strict."""
    path = Path(path)
    out = []
    for line_no, text in _data_lines(path):
        try:
            out.append(parse_ns(text.split()[0], "s"))
        except (ValueError, ArithmeticError) as e:
            raise InputError(f"{path}: line {line_no}: bad time {text[:30]!r}") from e
    t = np.array(out, dtype=np.int64)
    if len(t) > 1 and (np.diff(t) <= 0).any():
        i = int(np.argmax(np.diff(t) <= 0)) + 1
        raise InputError(f"{path}: line {_data_lines(path)[i][0]}: time not increasing")
    return t


def _pose_problem(text: str) -> tuple[np.ndarray | None, str]:
    """The 3x4 ``[R | t]`` of one pose line, or None and what is wrong with it."""
    try:
        v = np.array([float(f) for f in text.split()])
    except ValueError:
        return None, "a field is not a number"
    if v.shape != (12,):
        return None, f"expected 12 fields, got {v.size}"
    if not np.isfinite(v).all():
        return None, "non-finite value"
    r = v.reshape(3, 4)[:, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > _ROT_TOL or abs(np.linalg.det(r) - 1) > _ROT_TOL:
        return None, "rotation block is not a rotation"
    return v.reshape(3, 4), ""


def read_pose_matrices(path: str | Path) -> tuple[np.ndarray, list[int], int, ReadReport]:
    """KITTI pose lines of ``path``: matrices (M, 3, 4) of the good lines, their indices among the
    N data lines, N, and the row report (malformed lines skipped and counted)."""
    path = Path(path)
    lines = _data_lines(path)
    rep = ReadReport(rows=len(lines))
    mats, idx = [], []
    for k, (line_no, text) in enumerate(lines):
        m, problem = _pose_problem(text)
        if problem:
            rep.malformed += 1
            rep.note(line_no, problem)
            continue
        mats.append(m)
        idx.append(k)
    rep.used = len(mats)
    check_report(rep, path, "kitti")
    return np.array(mats), idx, len(lines), rep


def read_kitti_calib(path: str | Path, width: int, height: int, camera: str = "P0") -> CameraModel:
    """Pinhole model of ``camera`` (``P0`` = left grey) from ``calib.txt``; images are rectified."""
    path = Path(path)
    for line_no, text in _data_lines(path):
        key, _, rest = text.partition(":")
        if key.strip() != camera:
            continue
        try:
            p = np.array([float(f) for f in rest.split()]).reshape(3, 4)
        except ValueError as e:
            raise InputError(f"{path}: line {line_no}: {camera} is not 12 numbers") from e
        return CameraModel(width, height, float(p[0, 0]), float(p[1, 1]), float(p[0, 2]), float(p[1, 2]))
    raise InputError(f"{path}: no line {camera!r}")
