"""PX4's and MAVLink's frames to the project's and back, in one place (docs/design.md 2, 9.1 and
15.1): the ULog readers (:mod:`uavpose.io.ulog`, :mod:`uavpose.io.px4_reference`) and the MAVLink
link (:mod:`uavpose.io.mavlink`) convert through these.

PX4 and ArduPilot's body is FRD (x forward, y right, z down) and their local world NED; here B is
FLU (x forward, y left, z up) and W is ENU. So:

* a body vector (gyro, accelerometer, magnetometer, delta angle, body velocity or rate):
  ``(x, -y, -z)`` (:func:`body_frd_flu`);
* a world vector (position, velocity): ``(y, x, -z)`` (:func:`world_ned_enu`);
* a world attitude: ``q_WB = Q_ENU_NED ⊗ q_NED_FRD ⊗ Q_FRD_FLU`` (:func:`attitude_ned_frd_enu_flu`);
* a body attitude in some frame A: ``q_A_FLU = q_A_FRD ⊗ Q_FRD_FLU`` (:func:`body_frd_to_flu`);
  PX4's ``vehicle_visual_odometry`` keeps its own (NED-like) frame as the VO frame V, which the
  filter estimates (``T_WV``), so only its body side is converted;
* a downward distance sensor: ``R_BR = diag(1, -1, -1)`` (its +z, the beam, along FLU's -z).

The two fixed rotations are 180 degrees, their own inverses: each of the first three functions
maps both ways.
"""

from __future__ import annotations

import numpy as np

from ..geometry import quat_mul, quats_mul

FRD_FLU = np.array([1.0, -1.0, -1.0])  # a body vector's components in FLU from FRD, and back
Q_FRD_FLU = np.array([0.0, 1.0, 0.0, 0.0])  # 180 deg about x: FLU axes in FRD
Q_ENU_NED = np.array([0.0, np.sqrt(0.5), np.sqrt(0.5), 0.0])  # 180 deg about (1, 1, 0)/sqrt 2: NED axes in ENU
T_BR_DOWNWARD = np.diag([1.0, -1.0, -1.0, 1.0])  # a downward range sensor in the FLU body


def body_frd_flu(v: np.ndarray) -> np.ndarray:
    """A body vector (or rows of them) from FRD to FLU, or from FLU to FRD."""
    return np.asarray(v, dtype=float) * FRD_FLU


def world_ned_enu(v: np.ndarray) -> np.ndarray:
    """A world vector (or rows of them) from NED to ENU, or from ENU to NED: ``(y, x, -z)``."""
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 1], v[..., 0], -v[..., 2]], axis=-1)


def body_frd_to_flu(q_a_frd: np.ndarray) -> np.ndarray:
    """Attitudes (N, 4, w x y z) of an FRD body in a frame A, as of the FLU body: ``q ⊗ Q_FRD_FLU``."""
    q = np.asarray(q_a_frd, dtype=float)
    return quats_mul(q, np.broadcast_to(Q_FRD_FLU, q.shape))


def attitude_ned_frd_enu_flu(q: np.ndarray) -> np.ndarray:
    """``q_WB`` (ENU/FLU) of ``q_NED_FRD``, or ``q_NED_FRD`` of ``q_WB`` (Hamilton, w x y z), one
    or (N, 4); w kept >= 0 (one sign per rotation)."""
    q = np.asarray(q, dtype=float)
    if q.ndim == 1:  # one attitude (the live link's): the scalar product costs less than the broadcast one
        out = quat_mul(quat_mul(Q_ENU_NED, q), Q_FRD_FLU)
        return -out if out[0] < 0 else out
    out = body_frd_to_flu(quats_mul(np.broadcast_to(Q_ENU_NED, q.shape), q))
    return out * np.where(out[:, :1] < 0, -1.0, 1.0)


__all__ = ["FRD_FLU", "Q_ENU_NED", "Q_FRD_FLU", "T_BR_DOWNWARD", "attitude_ned_frd_enu_flu", "body_frd_flu",
           "body_frd_to_flu", "world_ned_enu"]
