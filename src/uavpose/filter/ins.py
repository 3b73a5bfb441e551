"""Strapdown INS mechanization (docs/design.md section 4; the paper's (P12)-(P15)).

One step goes from sample k-1 to sample k with bias-corrected rate and force at both ends:
trapezoidal increments, two-sample coning correction for attitude, rotation and sculling terms for
velocity, trapezoidal position. The readable numpy step :func:`ins_step` is the reference; the
batch kernel in :mod:`uavpose.filter.kernel` (numba) must agree with it to 1e-12.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry import quat_exp, quat_mul, quat_to_rot


@dataclass(frozen=True)
class InsState:
    """Nominal navigation state: ``p_WB`` [m], ``q_WB`` [w,x,y,z], ``v_WB`` [m/s]."""

    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray


@dataclass(frozen=True)
class Increments:
    """The previous step's increments (for the coning and sculling terms), body frame."""

    dtheta: np.ndarray  # [rad]
    dv: np.ndarray  # [m/s]

    @staticmethod
    def zero() -> "Increments":
        return Increments(np.zeros(3), np.zeros(3))


def ins_step(
    state: InsState,
    prev: Increments,
    omega0: np.ndarray,
    f0: np.ndarray,
    omega1: np.ndarray,
    f1: np.ndarray,
    dt_s: float,
    g_W: np.ndarray,
) -> tuple[InsState, Increments]:
    """One mechanization step (docs/design.md 4.1-4.4). ``omega*``, ``f*`` are bias-corrected [rad/s], [m/s^2].

    Body increments multiply on the right of Hamilton ``q_WB`` (the paper writes the left, (P13)).
    """
    if not dt_s > 0.0:
        raise InputError(f"imu: time step must be positive, got dt_s={dt_s!r}")
    dtheta = 0.5 * (omega0 + omega1) * dt_s
    dv = 0.5 * (f0 + f1) * dt_s
    sigma = dtheta + np.cross(prev.dtheta, dtheta) / 12.0  # two-sample coning (P13)
    r0 = quat_to_rot(state.q_WB)
    dv_corr = (
        dv
        + 0.5 * np.cross(dtheta, dv)
        + (np.cross(prev.dtheta, dv) + np.cross(prev.dv, dtheta)) / 12.0
    )  # rotation and sculling (P14)
    q1 = quat_mul(state.q_WB, quat_exp(sigma))
    q1 = q1 / np.linalg.norm(q1)
    v1 = state.v_WB + r0 @ dv_corr + g_W * dt_s
    p1 = state.p_WB + 0.5 * (state.v_WB + v1) * dt_s  # (P15)
    return InsState(p1, q1, v1), Increments(dtheta, dv)


def propagate_ins(
    state: InsState,
    t_s: np.ndarray,
    gyro_rad_s: np.ndarray,
    acc_m_s2: np.ndarray,
    b_g: np.ndarray,
    b_a: np.ndarray,
    g_W: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """INS alone over a sample sequence (no updates); returns p (N,3), q (N,4), v (N,3).

    The first sample is the start: ``state`` is at ``t_s[0]``.
    """
    n = len(t_s)
    p = np.empty((n, 3))
    q = np.empty((n, 4))
    v = np.empty((n, 3))
    p[0], q[0], v[0] = state.p_WB, state.q_WB, state.v_WB
    prev = Increments.zero()
    for k in range(1, n):
        state, prev = ins_step(
            state,
            prev,
            gyro_rad_s[k - 1] - b_g,
            acc_m_s2[k - 1] - b_a,
            gyro_rad_s[k] - b_g,
            acc_m_s2[k] - b_a,
            float(t_s[k] - t_s[k - 1]),
            g_W,
        )
        p[k], q[k], v[k] = state.p_WB, state.q_WB, state.v_WB
    return p, q, v
