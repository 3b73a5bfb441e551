"""The multirotor flight of the scenarios (docs/design.md section 12).

Horizontal speed, yaw and climb rate are smooth profiles (C3 smoothstep between knots). The
horizontal velocity follows the yaw, ``v_W = [s cos ψ, s sin ψ, v_z]``; acceleration and jerk are
analytic; position is the integral of the velocity by 4-point Gauss-Legendre per sample interval
(error far below 1e-9 m). The attitude is the multirotor's: body z along the thrust
``a_W − g_W``, body x as close as possible to the heading ``[cos ψ, sin ψ, 0]``; the body rate
comes from the analytic derivative of that frame, so the IMU samples are exact derivatives.
"""

from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .config import TrajectoryConfig
from .trajectory import Kinematics

_GL_NODES = np.array([-0.8611363115940526, -0.3399810435848563, 0.3399810435848563, 0.8611363115940526])
_GL_WEIGHTS = np.array([0.3478548451374538, 0.6521451548625461, 0.6521451548625461, 0.3478548451374538])


def smoothstep(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``S(x) = 35x⁴ − 84x⁵ + 70x⁶ − 20x⁷`` on [0, 1] (clipped) and its first two derivatives.
    S', S'', S''' vanish at both ends, so a profile built from it is C3."""
    x = np.clip(x, 0.0, 1.0)
    s = x**4 * (35.0 - 84.0 * x + 70.0 * x**2 - 20.0 * x**3)
    d1 = 140.0 * x**3 * (1.0 - x) ** 3
    d2 = 420.0 * x**2 * (1.0 - x) ** 2 * (1.0 - 2.0 * x)
    return s, d1, d2


def profile(knots: tuple[tuple[float, float], ...], t: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Value and first two time derivatives of a knot profile at ``t`` (constant outside)."""
    if not knots:
        raise ConfigError(f"trajectory.{name}: needs at least one knot")
    k_t = np.array([k[0] for k in knots], dtype=float)
    k_v = np.array([k[1] for k in knots], dtype=float)
    if (np.diff(k_t) <= 0.0).any():
        raise ConfigError(f"trajectory.{name}: knot times must increase, got {k_t.tolist()}")
    t = np.asarray(t, dtype=float)
    val = np.full_like(t, k_v[0])
    d1 = np.zeros_like(t)
    d2 = np.zeros_like(t)
    if len(k_t) < 2:
        return val, d1, d2
    seg = np.minimum(np.searchsorted(k_t, t, side="left") - 1, len(k_t) - 2)  # t in (k_t[j], k_t[j + 1]]: j
    after = seg >= 0  # after the first knot (past the last: the last segment, its S clipped to 1)
    j = seg[after]
    span = (k_t[1:] - k_t[:-1])[j]
    step = (k_v[1:] - k_v[:-1])[j]
    s, s1, s2 = smoothstep((t[after] - k_t[j]) / span)
    val[after] = k_v[j] + step * s
    moving = t[after] < k_t[j + 1]
    d1[after] = np.where(moving, step * s1 / span, 0.0)
    d2[after] = np.where(moving, step * s2 / span**2, 0.0)
    return val, d1, d2


def _channels(cfg: TrajectoryConfig, t: np.ndarray):
    speed = profile(cfg.speed_knots, t, "speed_knots")
    yaw_deg = profile(cfg.yaw_knots_deg, t, "yaw_knots_deg")
    yaw = tuple(np.radians(y) for y in yaw_deg)
    climb = profile(cfg.climb_knots, t, "climb_knots")
    return speed, yaw, climb


def velocity_W(cfg: TrajectoryConfig, t: np.ndarray) -> np.ndarray:
    """Velocity of B in W at ``t`` [m/s], (N, 3)."""
    (s, _, _), (psi, _, _), (vz, _, _) = _channels(cfg, t)
    return np.stack([s * np.cos(psi), s * np.sin(psi), vz], axis=1)


def position_W(cfg: TrajectoryConfig, t: np.ndarray) -> np.ndarray:
    """Position of B in W at sorted instants ``t`` >= 0: the integral of the velocity from 0."""
    t = np.asarray(t, dtype=float)
    edges = np.concatenate([[0.0], t])
    lo, hi = edges[:-1], edges[1:]
    half = 0.5 * (hi - lo)
    nodes = (0.5 * (hi + lo))[:, None] + half[:, None] * _GL_NODES[None, :]
    v = velocity_W(cfg, nodes.ravel()).reshape(len(t), len(_GL_NODES), 3)
    steps = np.einsum("nkd,k->nd", v, _GL_WEIGHTS) * half[:, None]
    return np.cumsum(steps, axis=0)


def _unit_and_rate(x: np.ndarray, x_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``u = x/|x|`` and ``u̇ = (ẋ − u (u·ẋ)) / |x|``; also |x|."""
    n = np.linalg.norm(x, axis=1, keepdims=True)
    u = x / n
    u_dot = (x_dot - u * np.sum(u * x_dot, axis=1, keepdims=True)) / n
    return u, u_dot, n[:, 0]


def multirotor_attitude(a_W: np.ndarray, j_W: np.ndarray, yaw: np.ndarray, yaw_rate: np.ndarray, gravity_m_s2: float):
    """``R_WB`` with body z along the thrust and body x toward the heading, and ``ω_B``.

    ``ω_B = vee(R_WBᵀ Ṙ_WB)`` from the analytic derivative of each column (no finite differences).
    """
    thrust = a_W + np.array([0.0, 0.0, gravity_m_s2])
    b3, b3_dot, _ = _unit_and_rate(thrust, j_W)
    zero = np.zeros_like(yaw)
    xc = np.stack([np.cos(yaw), np.sin(yaw), zero], axis=1)
    xc_dot = yaw_rate[:, None] * np.stack([-np.sin(yaw), np.cos(yaw), zero], axis=1)
    n = np.cross(b3, xc)
    n_dot = np.cross(b3_dot, xc) + np.cross(b3, xc_dot)
    b2, b2_dot, _ = _unit_and_rate(n, n_dot)
    b1 = np.cross(b2, b3)
    b1_dot = np.cross(b2_dot, b3) + np.cross(b2, b3_dot)
    r = np.stack([b1, b2, b3], axis=2)
    r_dot = np.stack([b1_dot, b2_dot, b3_dot], axis=2)
    omega_hat = np.einsum("nji,njk->nik", r, r_dot)
    omega_B = np.stack([omega_hat[:, 2, 1], omega_hat[:, 0, 2], omega_hat[:, 1, 0]], axis=1)
    return r, omega_B


def flight_kinematics(cfg: TrajectoryConfig, t: np.ndarray, gravity_m_s2: float) -> Kinematics:
    """Exact kinematics of the configured flight at sorted instants ``t`` (from 0)."""
    (s, s1, s2), (psi, psi1, psi2), (vz, vz1, vz2) = _channels(cfg, t)
    c, sn = np.cos(psi), np.sin(psi)
    v = np.stack([s * c, s * sn, vz], axis=1)
    a = np.stack([s1 * c - s * psi1 * sn, s1 * sn + s * psi1 * c, vz1], axis=1)
    along = s2 - s * psi1**2
    across = 2.0 * s1 * psi1 + s * psi2
    jerk = np.stack([along * c - across * sn, along * sn + across * c, vz2], axis=1)
    r, omega_B = multirotor_attitude(a, jerk, psi, psi1, gravity_m_s2)
    return Kinematics(t_s=np.asarray(t, dtype=float), p_W=position_W(cfg, t), v_W=v, a_W=a, R_WB=r, omega_B=omega_B)
