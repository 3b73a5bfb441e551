"""MAVLink's pose covariances against the project's (docs/design.md section 15.1); the vector and
attitude conversions are :mod:`uavpose.io.px4_frames`' (the same NED/FRD frames).

A covariance of ``[dp (W), dtheta (B)]`` becomes one of ``[dp (NED), dtheta (FRD)]`` by the same
linear maps as the vectors, ``C' = T C T^T`` with ``T = blkdiag(M_NED_ENU, M_FRD_FLU)``; both maps
are their own inverses, so it maps both ways.
"""

from __future__ import annotations

import numpy as np

from .px4_frames import FRD_FLU

M_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # v_NED = M v_ENU (and v_ENU = M v_NED)
M_FRD_FLU = np.diag(FRD_FLU)


def pose_covariance_ned_frd(P_pose: np.ndarray) -> np.ndarray:
    """The 6x6 covariance of ``[dp, dtheta]`` from (W ENU, B FLU) to (NED, FRD), or back."""
    T = np.zeros((6, 6))
    T[:3, :3], T[3:, 3:] = M_NED_ENU, M_FRD_FLU
    return T @ np.asarray(P_pose, dtype=float) @ T.T


def upper_triangle(C: np.ndarray) -> np.ndarray:
    """The 21 values of a 6x6 covariance's upper triangle, row by row (MAVLink's ``*_covariance``)."""
    return np.asarray(C, dtype=float)[np.triu_indices(6)]


def from_upper_triangle(values: np.ndarray) -> np.ndarray:
    """The symmetric 6x6 matrix of MAVLink's 21-value upper triangle."""
    C = np.zeros((6, 6))
    C[np.triu_indices(6)] = np.asarray(values, dtype=float)
    return C + np.triu(C, 1).T


__all__ = ["M_FRD_FLU", "M_NED_ENU", "from_upper_triangle", "pose_covariance_ned_frd", "upper_triangle"]
