"""The 15-state core of the error-state EKF (docs/design.md section 3): its nominal state, the slices of
its error state, injection and reset.

Error-state order ``[dp, dtheta, dv, dba, dbg]``, addressed by :class:`Idx`; the attitude error is
local: ``R_WB = R_hat_WB Exp(dtheta)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..geometry import quat_exp, quat_mul, skew


class Idx:
    """Slices of the 15-dim error state."""

    p = slice(0, 3)
    theta = slice(3, 6)
    v = slice(6, 9)
    ba = slice(9, 12)
    bg = slice(12, 15)
    N = 15


@dataclass(frozen=True)
class NominalState:
    """``p_WB`` [m], ``q_WB`` [w,x,y,z], ``v_WB`` [m/s], ``b_a`` [m/s^2], ``b_g`` [rad/s]."""

    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray

    def as_vector(self) -> np.ndarray:
        return np.concatenate([self.p_WB, self.q_WB, self.v_WB, self.b_a, self.b_g])

    @staticmethod
    def from_vector(x: np.ndarray) -> "NominalState":
        x = np.array(x, dtype=float)
        return NominalState(x[0:3], x[3:7], x[7:10], x[10:13], x[13:16])


def inject(x: NominalState, dx: np.ndarray) -> NominalState:
    """Add an error estimate to the nominal state (docs/design.md 3.3 step 4)."""
    q = quat_mul(x.q_WB, quat_exp(dx[Idx.theta]))
    return NominalState(
        x.p_WB + dx[Idx.p],
        q / np.linalg.norm(q),
        x.v_WB + dx[Idx.v],
        x.b_a + dx[Idx.ba],
        x.b_g + dx[Idx.bg],
    )


def reset_jacobian(dtheta: np.ndarray) -> np.ndarray:
    """``J = blkdiag(I, I - [dtheta x]/2, I, I, I)`` (docs/design.md 3.3 step 5; the paper omits it)."""
    j = np.eye(15)
    j[Idx.theta, Idx.theta] = np.eye(3) - 0.5 * skew(dtheta)
    return j


def check_unit_quaternion(q: np.ndarray, name: str, tol: float = 1e-6) -> np.ndarray:
    """A finite unit quaternion, else :class:`InputError` naming ``name``."""
    q = np.asarray(q, dtype=float)
    n2 = sum(v * v for v in q.tolist()) if q.shape == (4,) else np.nan  # not finite if any value is not
    if not math.isfinite(n2) and (q.shape != (4,) or not np.isfinite(q).all()):
        raise InputError(f"{name}: expected 4 finite values [w, x, y, z], got {q.tolist()}")
    n = math.sqrt(n2) if math.isfinite(n2) else float(np.linalg.norm(q))
    if abs(n - 1.0) > tol:
        raise InputError(f"{name}: quaternion is not unit (norm {n:.9f})")
    return q
