"""Aligning an estimate to ground truth before comparing them (docs/design.md section 10, eval).

``align(est, gt, method)`` takes two *associated* trajectories of equal length and returns a new,
aligned estimate and the transform ``x_gt ~ s R x_est + t``. Methods:

- ``se3``   Umeyama (1991) rigid fit of the positions, as evo's ``align`` (``correct_scale=False``);
- ``sim3``  Umeyama with scale, as evo's ``align(correct_scale=True)`` (for monocular VO);
- ``posyaw`` 4-DoF: translation and a rotation about W's z (gravity is observable, yaw is not),
  closed form, as rpg_trajectory_evaluation's ``align_posyaw``;
- ``origin`` the first poses coincide: ``T_align = T_gt0 inv(T_est0)`` (evo #195 had this product
  the wrong way round);
- ``none``  identity.

The input is never modified (evo's ``align`` changes its trajectory in place).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry import quats_mul, rot_to_quat
from ..io.trajectory import Trajectory
from .trajectory import as_trajectory

METHODS = ("se3", "sim3", "posyaw", "origin", "none")


@dataclass(frozen=True, eq=False)
class Alignment:
    """``x_gt = s R x_est + t``: rotation ``R`` (3, 3), translation ``t`` (3,) [m], scale ``s``."""

    method: str
    R: np.ndarray
    t: np.ndarray
    s: float

    def matrix(self) -> np.ndarray:
        """The 4x4 Sim(3) matrix ``[[s R, t], [0, 1]]``."""
        m = np.eye(4)
        m[:3, :3] = self.s * self.R
        m[:3, 3] = self.t
        return m

    def apply(self, traj: Trajectory) -> Trajectory:
        """A new trajectory: positions ``s R p + t``, attitudes ``R R_WB``."""
        traj = as_trajectory(traj)
        p = self.s * traj.p @ self.R.T + self.t
        q = quats_mul(rot_to_quat(self.R), traj.q_wxyz)
        return Trajectory(traj.t_s, p, q)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {"method": self.method, "R": self.R.tolist(), "t": self.t.tolist(), "s": float(self.s)}


def umeyama(x: np.ndarray, y: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """``R, t, s`` minimising ``sum |y_i - (s R x_i + t)|^2`` for (N, 3) point sets (Umeyama 1991)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    mean_x, mean_y = x.mean(axis=0), y.mean(axis=0)
    dx, dy = x - mean_x, y - mean_y
    var_x = float(np.sum(dx * dx)) / len(x)
    cov_yx = dy.T @ dx / len(x)
    u, d, vt = np.linalg.svd(cov_yx)
    if np.count_nonzero(d > np.finfo(float).eps) < 2:
        raise InputError(f"align: degenerate point set ({len(x)} positions), Umeyama alignment impossible")
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0.0:
        sign[2, 2] = -1.0  # a rotation, not a reflection (Umeyama eq. 43)
    r = u @ sign @ vt
    s = float(np.trace(np.diag(d) @ sign)) / var_x if with_scale else 1.0
    return r, mean_y - s * r @ mean_x, s


def posyaw(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``R_z(yaw), t`` minimising ``sum |y_i - (R_z x_i + t)|^2``, closed form."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    mean_x, mean_y = x.mean(axis=0), y.mean(axis=0)
    dx, dy = x - mean_x, y - mean_y
    # the cost depends on yaw only through  cos(yaw) * a + sin(yaw) * b
    a = float(np.sum(dx[:, 0] * dy[:, 0] + dx[:, 1] * dy[:, 1]))
    b = float(np.sum(dx[:, 0] * dy[:, 1] - dx[:, 1] * dy[:, 0]))
    if np.hypot(a, b) <= np.finfo(float).eps * max(1.0, float(np.sum(dx * dx))):
        raise InputError(f"align: degenerate horizontal motion ({len(x)} positions), yaw not observable")
    yaw = np.arctan2(b, a)
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return r, mean_y - r @ mean_x


def _origin(est: Trajectory, gt: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    r_est0, r_gt0 = est.subset([0]).rotations()[0], gt.subset([0]).rotations()[0]
    r = r_gt0 @ r_est0.T
    return r, gt.p[0] - r @ est.p[0]


def fit(est: Trajectory, gt: Trajectory, method: str = "se3", n: int | None = None) -> Alignment:
    """The alignment of associated ``est`` onto ``gt``; ``n`` = use only the first n poses."""
    est, gt = as_trajectory(est), as_trajectory(gt)
    if method not in METHODS:
        raise InputError(f"align: unknown method {method!r}, expected one of {', '.join(METHODS)}")
    if len(est) != len(gt):
        raise InputError(f"align: trajectories must be associated first ({len(est)} vs {len(gt)} poses)")
    if len(est) == 0:
        raise InputError("align: empty trajectories")
    k = len(est) if n is None or n <= 0 else min(n, len(est))
    x, y = est.p[:k], gt.p[:k]
    if method in ("se3", "sim3"):
        r, t, s = umeyama(x, y, with_scale=method == "sim3")
    elif method == "posyaw":
        r, t = posyaw(x, y)
        s = 1.0
    elif method == "origin":
        r, t = _origin(est, gt)
        s = 1.0
    else:
        r, t, s = np.eye(3), np.zeros(3), 1.0
    return Alignment(method, r, t, s)


def align(
    est: Trajectory, gt: Trajectory, method: str = "se3", n: int | None = None
) -> tuple[Trajectory, Alignment]:
    """A new estimate aligned to ``gt`` by ``method`` and the transform used; inputs unchanged."""
    a = fit(est, gt, method, n)
    return a.apply(est), a
