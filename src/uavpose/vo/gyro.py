"""The integrated gyro as a rotation *prior* of the VO (issue 15, builds 1 and 2).

:class:`GyroPrior` integrates the body rate between two camera instants and turns it into the
camera's relative rotation with the camera-IMU extrinsics ``R_BC``. The VO uses it only to *start*
things: the predicted pose of the projection search and the pose optimisation's first iterate, the
seed of a two-view motion hypothesis that image-only two-view BA then refines, the tie-break
between the two motions of a planar homography, and the derotated flow that tells a small
translation from a still or rotation-only pair. It never enters a cost the VO minimises, so the
VO's rotations stay a measurement of the images (and the VO-vs-gyro check of
:func:`uavpose.eval.rotation_check.vo_gyro_rotation_errors` is not circular).

Rates are integrated piecewise constant (the sample at the start of each IMU interval), the
orientation ``R_B0Bk`` cumulated once at construction; a time between samples takes the partial
step. ``time_offset_s`` is the filter's ``t_d`` (docs/design.md 3.9, ``vision.time_offset_s``):
the image stamped ``t`` was taken at IMU time ``t + t_d``.

:meth:`GyroPrior.from_imu` removes the mean rate of the recording's first static window (the
alignment's, ``uavpose.align``): the simulator's turn-on bias (0.1 deg/s per axis) turns the raw
prior 0.24 deg over the first 2 s of a climb, 0.03 deg once removed. The VO's callers do not use
it yet: it moved the take-off scale of paper-outdoor seed 2 from -6.7 % to -13.5 % (docs/design.md 13.17).
"""

from __future__ import annotations

import copy
import logging

import numpy as np

from ..align import find_static_window
from ..config import Config
from ..dataset import ImuStream
from ..errors import InputError
from ..geometry import so3_exp

log = logging.getLogger(__name__)


def _rodrigues_batch(phi: np.ndarray) -> np.ndarray:
    """Exp of many rotation vectors (N,3) -> (N,3,3)."""
    th = np.linalg.norm(phi, axis=1)
    small = th < 1e-12
    a = np.where(small, 1.0, np.sin(th) / np.where(small, 1.0, th))
    b = np.where(small, 0.5, (1.0 - np.cos(th)) / np.where(small, 1.0, th * th))
    K = np.zeros((len(phi), 3, 3))
    K[:, 0, 1], K[:, 0, 2] = -phi[:, 2], phi[:, 1]
    K[:, 1, 0], K[:, 1, 2] = phi[:, 2], -phi[:, 0]
    K[:, 2, 0], K[:, 2, 1] = -phi[:, 1], phi[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


class GyroPrior:
    """Relative camera rotations from the integrated gyro. See the module docstring.

    ``t_s`` (N,) IMU times [s] (the camera's clock is ``t_s - time_offset_s``); ``gyro_rad_s`` (N,3)
    rate in B [rad/s]; ``R_BC`` the camera's rotation in B; ``bias_rad_s`` a gyro bias removed
    first (the VO does not estimate one; 10 deg/h is 0.0001 deg over a 40 ms frame)."""

    def __init__(self, t_s: np.ndarray, gyro_rad_s: np.ndarray, R_BC: np.ndarray,
                 time_offset_s: float = 0.0, bias_rad_s: np.ndarray | None = None) -> None:
        t = np.asarray(t_s, float)
        w = np.asarray(gyro_rad_s, float) - (np.zeros(3) if bias_rad_s is None else np.asarray(bias_rad_s, float))
        if len(t) < 2 or w.shape != (len(t), 3):
            raise ValueError("GyroPrior: needs at least two IMU samples with (N,3) rates")
        self.t_s = t
        self.w = w
        self.R_BC = np.asarray(R_BC, float)[:3, :3]
        self.offset = float(time_offset_s)  # t_d
        steps = _rodrigues_batch(w[:-1] * np.diff(t)[:, None])
        R = np.empty((len(t), 3, 3))
        R[0] = np.eye(3)
        for k in range(len(steps)):  # R_B0B(k+1) = R_B0Bk Exp(w_k dt_k)
            R[k + 1] = R[k] @ steps[k]
        self._R = R

    @classmethod
    def from_imu(cls, imu: ImuStream, T_BC: np.ndarray, time_offset_s: float = 0.0) -> "GyroPrior":
        """The prior of a recording's IMU, its bias the mean rate of the first static window (none
        removed, with a warning, when the recording has no still stretch)."""
        bias = None
        try:
            w = find_static_window(imu, Config())
            i0, i1 = np.searchsorted(imu.t_s, [w.t_start_s, w.t_end_s])
            bias = imu.gyro_rad_s[i0:i1].mean(axis=0)
        except InputError:
            log.warning("VO gyro prior: no static window in the IMU, the gyro's bias is not removed")
        return cls(imu.t_s, imu.gyro_rad_s, T_BC, time_offset_s, bias)

    def with_offset(self, time_offset_s: float) -> "GyroPrior":
        """The same integration at another ``t_d`` (the arrays shared, nothing integrated again)."""
        g = copy.copy(self)
        g.offset = float(time_offset_s)
        return g

    def covers(self, t_cam_s: float) -> bool:
        t = t_cam_s + self.offset
        return bool(self.t_s[0] <= t <= self.t_s[-1])

    def _body_at(self, t_cam_s: float) -> np.ndarray:
        t = float(np.clip(t_cam_s + self.offset, self.t_s[0], self.t_s[-1]))
        k = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self.t_s) - 1))
        return self._R[k] @ so3_exp(self.w[k] * (t - self.t_s[k]))

    def rotation(self, t0_s: float, t1_s: float) -> np.ndarray:
        """``R_C0C1``: the camera's orientation at ``t1_s`` in its frame at ``t0_s`` (camera clock)."""
        R_B0B1 = self._body_at(t0_s).T @ self._body_at(t1_s)
        return self.R_BC.T @ R_B0B1 @ self.R_BC


__all__ = ["GyroPrior"]
