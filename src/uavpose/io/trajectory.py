"""Trajectory files: TUM, ORB-SLAM3 (EuRoC-style ns stamps), KITTI poses (+ times), EuRoC ground truth.

A :class:`Trajectory` holds poses ``T_WB`` (or whatever pose the file holds; docs/design.md section 2):
``t_s`` float64 seconds since ``t0_ns`` (int64 ns on the file's clock; None when the file has no
clock, i.e. KITTI poses without a times file, where ``t_s`` is the frame index), positions ``p``
(N, 3) [m], Hamilton quaternions ``q_wxyz`` (N, 4), and, from EuRoC ground truth, ``v`` [m/s],
``b_g`` [rad/s], ``b_a`` [m/s^2]. Files storing ``x y z w`` are reordered here. It is the one
trajectory type of the package: the readers return it and ``uavpose.eval`` consumes it.

Rules checked at construction (as evo's ``PoseTrajectory3D.check`` would have them):

* ``t_s`` (N,), every array (N, width), all finite;
* ``t_s`` strictly increasing (a repeated stamp is an error: evo's check refuses duplicates, and
  a pose pair with dt = 0 has no velocity);
* quaternions unit to 1e-3 (the readers' malformed-row tolerance), then renormalised
  ``q / |q|``, except on a trajectory with a clock (``t0_ns`` set: a file's or a dataset's
  record), which keeps quaternions unit to 1e-12 bit for bit so read -> write -> read is exact.
  Dividing by a norm that rounds to 1 still moves the last bit, and the evaluation numbers
  (clockless trajectories, absolute seconds) were computed on the renormalised values;
* arrays are private read-only copies: no function can change a trajectory it was given (evo's
  ``align`` changes its input in place; STYLE.md).

Format detection of :func:`read_trajectory` with ``fmt="auto"`` (the first data row decides):

1. a ``.csv`` name, or a comma in the first data row -> ``euroc_gt``
   (``t_ns, p_x, p_y, p_z, q_w, q_x, q_y, q_z[, v(3), b_w(3), b_a(3)]``);
2. 12 whitespace fields -> ``kitti`` (3x4 ``[R | t]`` row by row, no stamps);
3. 8 whitespace fields -> ``orbslam3`` when the first field is >= 1e14 (a stamp in ns: 1e14 s
   would be three million years), else ``tum`` (seconds; ORB-SLAM2 writes this too);
4. anything else is an :class:`InputError`. ``fmt`` forces a format.

Rows are read under the policy of :mod:`uavpose.io.table` (bad rows skipped and counted in
``report``; more than 1 % bad is an error). Writers are atomic and print stamps exactly (ns as
integers, seconds with 9 decimals) and values with Python's shortest exact repr, so
read -> write -> read reproduces the trajectory.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz, quats_to_rots, rots_to_quats
from .assemble import to_ns, to_seconds
from .atomic import atomic_write_text
from .checks import unit_quaternion_rows
from .kitti import find_times_file, read_pose_matrices, read_times
from .table import Table, finish, read_table

log = logging.getLogger(__name__)
FORMATS = ("tum", "orbslam3", "kitti", "euroc_gt")
_NS_STAMP_MIN = 1e14  # a first field at least this large is a stamp in ns (rule 3 above)
_UNIT_TOL = 1e-3  # |q| - 1 beyond this is not a unit quaternion (as io.checks.unit_quaternion_rows)
_EXACT_TOL = 1e-12  # |q| - 1 within this is kept bit for bit (exact round trips)
EUROC_GT_HEADER = ("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], "
                   "q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], "
                   "b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], "
                   "b_a_RS_S_z [m s^-2]")


MAX_COORDINATE_M = 1e7
"""Larger positions are no local trajectory's (ten thousand kilometres): a corrupt value, refused
before an alignment's SVD spends minutes on it."""


def _read_only(a: np.ndarray, name: str, width: int | None, n: int | None) -> np.ndarray:
    """A finite float copy of ``a`` of shape (n,) or (n, width), made read-only."""
    a = np.array(a, dtype=float, copy=True)
    tail = () if width is None else (width,)
    if a.ndim != 1 + len(tail) or a.shape[1:] != tail or (n is not None and len(a) != n):
        want = ("N" if n is None else n,) + tail
        raise InputError(f"trajectory.{name}: expected shape {want}, got {a.shape}")
    if not np.isfinite(a).all():
        row = int(np.argwhere(~np.isfinite(a))[0][0])
        raise InputError(f"trajectory.{name}: non-finite value at row {row}")
    if name == "p" and len(a) and np.abs(a).max() > MAX_COORDINATE_M:
        row = int(np.argwhere(np.abs(a) > MAX_COORDINATE_M)[0][0])
        raise InputError(f"trajectory.p: |coordinate| above {MAX_COORDINATE_M:g} m at row {row} "
                         f"({a[row].tolist()}): not a local trajectory")
    a.flags.writeable = False
    return a


def _increasing(t: np.ndarray) -> None:
    dt = np.diff(t)
    if (dt < 0).any():
        raise InputError(f"trajectory.t_s: time goes backwards at row {int(np.argmax(dt < 0)) + 1}")
    if (dt == 0).any():
        raise InputError(f"trajectory.t_s: repeated stamp at row {int(np.argmax(dt == 0)) + 1} "
                         f"(stamps must be strictly increasing)")


def _unit(q: np.ndarray, keep_exact: bool) -> np.ndarray:
    norms = np.linalg.norm(q, axis=1)
    off = np.abs(norms - 1.0)
    if (off > _UNIT_TOL).any():
        row = int(np.argmax(off > _UNIT_TOL))
        raise InputError(f"trajectory.q_wxyz: not a unit quaternion at row {row} (|q| = {norms[row]:.6f})")
    if not keep_exact or (off > _EXACT_TOL).any():
        q = q / norms[:, None]
        q.flags.writeable = False
    return q


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Timed poses; ``t_s`` seconds since ``t0_ns`` (strictly increasing), ``q_wxyz`` Hamilton.

    Rules in the module docstring; ``report`` is the reader's row report (empty when built).
    """

    t_s: np.ndarray
    p: np.ndarray
    q_wxyz: np.ndarray
    t0_ns: int | None = None
    v: np.ndarray | None = None
    b_g: np.ndarray | None = None
    b_a: np.ndarray | None = None
    report: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = _read_only(self.t_s, "t_s", None, None)
        _increasing(t)
        object.__setattr__(self, "t_s", t)
        for name in ("p", "q_wxyz", "v", "b_g", "b_a"):
            a = getattr(self, name)
            if a is not None:
                object.__setattr__(self, name, _read_only(a, name, 4 if name == "q_wxyz" else 3, len(t)))
        object.__setattr__(self, "q_wxyz", _unit(self.q_wxyz, keep_exact=self.t0_ns is not None))
        if self.t0_ns is not None:
            object.__setattr__(self, "t0_ns", int(self.t0_ns))

    def __len__(self) -> int:
        return len(self.t_s)

    def t_ns(self) -> np.ndarray:
        """Int64 stamps on the file clock (needs ``t0_ns``)."""
        if self.t0_ns is None:
            raise InputError("trajectory has no clock (t0_ns is None)")
        return to_ns(self.t_s, self.t0_ns)

    def with_epoch(self, t0_ns: int) -> Trajectory:
        """The same trajectory with ``t_s`` counted from ``t0_ns`` (e.g. a dataset's epoch)."""
        return Trajectory(to_seconds(self.t_ns(), t0_ns), self.p, self.q_wxyz, int(t0_ns),
                          self.v, self.b_g, self.b_a, self.report)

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

    def subset(self, idx: np.ndarray | slice | list) -> Trajectory:
        """A new trajectory with the poses at ``idx`` (an index array, slice or boolean mask)."""
        extra = {k: None if a is None else a[idx] for k, a in (("v", self.v), ("b_g", self.b_g), ("b_a", self.b_a))}
        return Trajectory(self.t_s[idx], self.p[idx], self.q_wxyz[idx], self.t0_ns, report=self.report, **extra)


def from_rotations(t_s: np.ndarray, p: np.ndarray, r: np.ndarray, t0_ns: int | None = None) -> Trajectory:
    """Trajectory from positions and rotation matrices ``R_WB`` (N, 3, 3)."""
    return Trajectory(t_s, p, rots_to_quats(r), t0_ns)


# ------------------------------------------------------------------------------------- reading


def detect_format(path: str | Path) -> str:
    """The format of ``path`` by the rule in the module docstring."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        return "euroc_gt"
    try:
        with open(path, "rb") as f:
            head = f.read(65536).decode("utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from e
    for line_no, line in enumerate(head.splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        if "," in text:
            return "euroc_gt"
        fields = text.split()
        if len(fields) == 12:
            return "kitti"
        if len(fields) == 8:
            try:
                return "orbslam3" if abs(float(fields[0])) >= _NS_STAMP_MIN else "tum"
            except ValueError:
                continue  # a text header line without '#'
        raise InputError(f"{path}: line {line_no}: cannot tell the trajectory format from {len(fields)} fields "
                         f"(8 = TUM/ORB-SLAM3, 12 = KITTI, comma = EuRoC csv)")
    raise InputError(f"{path}: no data rows (trajectory)")


def _refuse_far_positions(tab, path: Path) -> None:
    """A position beyond :data:`MAX_COORDINATE_M` is a corrupt row: refused with the file's line."""
    far = np.abs(tab.values[:, 0:3]).max(axis=1) > MAX_COORDINATE_M if len(tab.values) else np.zeros(0, bool)
    if far.any():
        i = int(np.argmax(far))
        raise InputError(f"{path}: line {int(tab.line_no[i])}: |coordinate| above {MAX_COORDINATE_M:g} m "
                         f"({tab.values[i, 0:3].tolist()}): not a local trajectory")


def read_trajectory(path: str | Path, fmt: str = "auto", times: str | Path | None = None,
                    t0_ns: int | None = None) -> Trajectory:
    """Read a trajectory file; ``fmt`` one of ``auto``, ``tum``, ``orbslam3``, ``kitti``, ``euroc_gt``.

    ``times``: KITTI times file (default: ``times.txt`` beside the poses or in their parent
    folder). ``t0_ns``: epoch of the returned ``t_s`` (default: the file's first stamp).
    """
    path = Path(path)
    fmt = detect_format(path) if fmt == "auto" else fmt
    if fmt == "tum" or fmt == "orbslam3":
        tab = read_table(path, 8, sep=None, time_unit="s" if fmt == "tum" else "ns")
        tab = tab.drop(unit_quaternion_rows(tab.values[:, 3:7]), "quaternion is not unit")
        tab = finish(tab, fmt)
        _refuse_far_positions(tab, path)
        q = quat_xyzw_to_wxyz(tab.values[:, 3:7])
        return _from_ns(tab, tab.values[:, 0:3], q, t0_ns)
    if fmt == "euroc_gt":
        tab = read_table(path, (8, 17), sep=",", time_unit="ns")
        tab = tab.drop(unit_quaternion_rows(tab.values[:, 3:7]), "quaternion is not unit")
        full = len(tab.values) > 0 and not np.isnan(tab.values[:, 7:]).any()
        if not full:  # a mix of 8- and 17-column rows: keep only the pose
            tab.values = tab.values[:, :7]
        tab = finish(tab, fmt)
        _refuse_far_positions(tab, path)
        extra = {}
        if full:
            extra = {"v": tab.values[:, 7:10], "b_g": tab.values[:, 10:13], "b_a": tab.values[:, 13:16]}
        return _from_ns(tab, tab.values[:, 0:3], tab.values[:, 3:7], t0_ns, **extra)
    if fmt == "kitti":
        return read_kitti_poses(path, times, t0_ns)
    raise InputError(f"{path}: unknown trajectory format {fmt!r} (one of auto, {', '.join(FORMATS)})")


def read_kitti_poses(path: str | Path, times: str | Path | None = None, t0_ns: int | None = None) -> Trajectory:
    """KITTI poses (+ times, found by :func:`uavpose.io.kitti.find_times_file` unless given)."""
    path = Path(path)
    m, idx, n_lines, rep = read_pose_matrices(path)
    times_path = Path(times) if times is not None else find_times_file(path)
    if times_path is None:
        log.warning("%s: no KITTI times file found; t_s is the frame index", path)
        return _file_trajectory(path, np.array(idx, dtype=float), m[:, :, 3], rots_to_quats(m[:, :, :3]), None,
                                report=rep.as_dict())
    t_ns = read_times(times_path)
    if len(t_ns) != n_lines:
        raise InputError(f"{times_path}: {len(t_ns)} times for {n_lines} poses in {path}")
    t_ns = t_ns[idx]
    t0 = int(t_ns[0]) if t0_ns is None else int(t0_ns)
    return _file_trajectory(path, to_seconds(t_ns, t0), m[:, :, 3], rots_to_quats(m[:, :, :3]), t0,
                            report=rep.as_dict())


def _file_trajectory(path: Path, *args, **kwargs) -> Trajectory:
    """A :class:`Trajectory` of rows read from ``path``; a rule it breaks is an error naming the file."""
    try:
        return Trajectory(*args, **kwargs)
    except InputError as e:
        raise InputError(f"{path}: {e}") from None


def _from_ns(tab: Table, p: np.ndarray, q: np.ndarray, t0_ns: int | None, **extra: np.ndarray) -> Trajectory:
    t0 = int(tab.t_ns[0]) if t0_ns is None else int(t0_ns)
    return _file_trajectory(tab.path, to_seconds(tab.t_ns, t0), p, q, t0, report=tab.report.as_dict(), **extra)


# ------------------------------------------------------------------------------------- writing


def format_seconds(t_ns: int) -> str:
    """Exact decimal seconds of an int ns stamp, 9 decimals."""
    sign = "-" if t_ns < 0 else ""
    a, b = divmod(abs(int(t_ns)), 1_000_000_000)
    return f"{sign}{a}.{b:09d}"


def _stamps_s(traj: Trajectory) -> list[str]:
    if traj.t0_ns is None:
        return [repr(float(t)) for t in traj.t_s]
    return [format_seconds(t) for t in traj.t_ns().tolist()]


def _rows(cols: list[np.ndarray]) -> list[str]:
    """Each row's values as repr (the shortest text that reads back to the same float), space-separated."""
    data = np.column_stack(cols)
    line = " ".join(["%r"] * data.shape[1])
    return [line % tuple(row) for row in data.tolist()]


def write_tum(traj: Trajectory, path: str | Path) -> None:
    """TUM ``t tx ty tz qx qy qz qw``, t in s with 9 decimals, one '#' header line."""
    body = _rows([traj.p, quat_wxyz_to_xyzw(traj.q_wxyz)])
    lines = [f"{t} {r}" for t, r in zip(_stamps_s(traj), body)]
    atomic_write_text(path, "# timestamp tx ty tz qx qy qz qw\n" + "".join(s + "\n" for s in lines))


def write_orbslam3(traj: Trajectory, path: str | Path) -> None:
    """ORB-SLAM3 EuRoC-style ``t_ns tx ty tz qx qy qz qw`` (no header), stamps as integers."""
    body = _rows([traj.p, quat_wxyz_to_xyzw(traj.q_wxyz)])
    lines = [f"{t} {r}" for t, r in zip(traj.t_ns().tolist(), body)]
    atomic_write_text(path, "".join(s + "\n" for s in lines))


def write_kitti(traj: Trajectory, path: str | Path, times_path: str | Path | None = None) -> None:
    """KITTI poses (3x4 ``[R | t]`` row-major per line); stamps to ``times_path`` when given (in s)."""
    r = quats_to_rots(traj.q_wxyz)
    mats = np.concatenate([r, traj.p[:, :, None]], axis=2).reshape(len(traj), 12)
    atomic_write_text(path, "".join(s + "\n" for s in _rows([mats])))
    if times_path is not None:
        atomic_write_text(times_path, "".join(s + "\n" for s in _stamps_s(traj)))


def write_euroc_gt(traj: Trajectory, path: str | Path) -> None:
    """EuRoC ``state_groundtruth_estimate0/data.csv``: ns, p, q(w,x,y,z)[, v, b_w, b_a]."""
    cols = [traj.p, traj.q_wxyz]
    full = traj.v is not None and traj.b_g is not None and traj.b_a is not None
    header = EUROC_GT_HEADER if full else ",".join(EUROC_GT_HEADER.split(",")[:8])
    if full:
        cols += [traj.v, traj.b_g, traj.b_a]
    body = [",".join(map(repr, row)) for row in np.column_stack(cols).tolist()]
    lines = [f"{t},{r}" for t, r in zip(traj.t_ns().tolist(), body)]
    atomic_write_text(path, header + "\n" + "".join(s + "\n" for s in lines))


def write_trajectory(traj: Trajectory, path: str | Path, fmt: str) -> None:
    """Write ``traj`` in ``fmt`` (one of :data:`FORMATS`)."""
    writers = {"tum": write_tum, "orbslam3": write_orbslam3, "kitti": write_kitti, "euroc_gt": write_euroc_gt}
    if fmt not in writers:
        raise InputError(f"{path}: unknown trajectory format {fmt!r} (one of {', '.join(FORMATS)})")
    writers[fmt](traj, path)
