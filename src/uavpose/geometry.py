"""SO(3) and Hamilton quaternions (docs/design.md section 2). numpy only (scipy in the two ``*_scipy`` conversions).

Conventions: quaternions are Hamilton, stored ``[w, x, y, z]``; ``q_AB`` maps vectors in B to A.
``skew(a) @ b == cross(a, b)``. Rotation vectors use the right (local) perturbation
``R = R_hat @ so3_exp(dtheta)``. Functions are pure: they never modify their input.
"""

from __future__ import annotations

import numpy as np

_SMALL = 1e-8


def _floats(a) -> list[float]:
    """A short float64 vector's entries as Python floats: the same IEEE arithmetic as numpy's
    scalars, without their per-operation cost (a 3x3 from a quaternion: ~4x faster)."""
    return a.tolist() if isinstance(a, np.ndarray) and a.dtype == np.float64 else [float(v) for v in a]


def skew(a: np.ndarray) -> np.ndarray:
    """The 3x3 skew matrix ``[a x]`` (docs/design.md section 2, not the paper's (P20))."""
    ax, ay, az = _floats(a)
    return np.array([[0.0, -az, ay], [az, 0.0, -ax], [-ay, ax, 0.0]])


def vee(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`skew` for a skew-symmetric 3x3 matrix."""
    return np.array([m[2, 1], m[0, 2], m[1, 0]])


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix ``Exp(phi)`` of a rotation vector (Rodrigues, series near 0)."""
    phi = np.asarray(phi, dtype=float)
    angle = float(np.sqrt(phi @ phi))
    k = skew(phi)
    if angle < _SMALL:
        return np.eye(3) + k + 0.5 * (k @ k)
    a = np.sin(angle) / angle
    b = (1.0 - np.cos(angle)) / (angle * angle)
    return np.eye(3) + a * k + b * (k @ k)


def so3_log(r: np.ndarray) -> np.ndarray:
    """Rotation vector ``Log(R)`` in the ball of radius pi; stable near 0 and near pi."""
    return quat_to_rotvec(rot_to_quat(r))


def right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian ``J_r(phi)``: ``Exp(phi + d) ~= Exp(phi) Exp(J_r(phi) d)``."""
    phi = np.asarray(phi, dtype=float)
    angle = float(np.sqrt(phi @ phi))
    k = skew(phi)
    if angle < 1e-5:
        return np.eye(3) - 0.5 * k + (k @ k) / 6.0
    a = (1.0 - np.cos(angle)) / (angle * angle)
    b = (angle - np.sin(angle)) / (angle**3)
    return np.eye(3) - a * k + b * (k @ k)


def right_jacobian_inv(phi: np.ndarray) -> np.ndarray:
    """Inverse of :func:`right_jacobian`."""
    phi = np.asarray(phi, dtype=float)
    angle = float(np.sqrt(phi @ phi))
    k = skew(phi)
    if angle < 1e-5:
        return np.eye(3) + 0.5 * k + (k @ k) / 12.0
    c = 1.0 / (angle * angle) - (1.0 + np.cos(angle)) / (2.0 * angle * np.sin(angle))
    return np.eye(3) + 0.5 * k + c * (k @ k)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle [deg] of the rotation ``R_aᵀ R_b`` between two rotations, from its trace, in [0, 180]."""
    return float(np.degrees(np.arccos(np.clip((np.trace(R_a.T @ R_b) - 1) / 2, -1.0, 1.0))))


# ---------------------------------------------------------------- quaternions [w, x, y, z]


def quat_mul(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Hamilton product ``q ⊗ p``."""
    w1, x1, y1, z1 = q
    w2, x2, y2, z2 = p
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Conjugate (the inverse of a unit quaternion)."""
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with non-negative w (one sign per rotation)."""
    q = np.asarray(q, dtype=float)
    n = float(np.sqrt(q @ q))
    q = q / n
    return -q if q[0] < 0.0 else q


def quat_exp(phi: np.ndarray) -> np.ndarray:
    """Quaternion ``Exp(phi) = [cos(|phi|/2), sin(|phi|/2) phi/|phi|]``, series near 0 (docs/design.md 4.2)."""
    phi = np.asarray(phi, dtype=float)
    angle2 = float(phi @ phi)
    if angle2 < _SMALL * _SMALL * 1e4:
        # cos(a/2) ~ 1 - a^2/8, sin(a/2)/a ~ 1/2 - a^2/48
        return np.array([1.0 - angle2 / 8.0, *(phi * (0.5 - angle2 / 48.0))])
    angle = np.sqrt(angle2)
    half = 0.5 * angle
    return np.array([np.cos(half), *(phi * (np.sin(half) / angle))])


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Rotation vector of a unit quaternion, angle in [0, pi]."""
    q = np.asarray(q, dtype=float)
    if q[0] < 0.0:
        q = -q
    v = q[1:]
    s = float(np.sqrt(v @ v))
    if s < 1e-12:
        return 2.0 * v / q[0]
    angle = 2.0 * np.arctan2(s, q[0])
    return v * (angle / s)


def quat_to_rot(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit quaternion ``[w, x, y, z]``."""
    w, x, y, z = _floats(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rot_to_quat(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w >= 0) of a rotation matrix (Shepperd's method, stable everywhere)."""
    m = np.asarray(r, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    return quat_normalize(np.array(q))


def quat_xyzw_to_wxyz(q_xyzw: np.ndarray) -> np.ndarray:
    """Reorder ``[..., x, y, z, w]`` (TUM, ORB-SLAM, ROS) to ``[..., w, x, y, z]``."""
    q_xyzw = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q_xyzw[..., 3:4], q_xyzw[..., 0:3]], axis=-1)


def quat_wxyz_to_xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    """Reorder ``[..., w, x, y, z]`` to ``[..., x, y, z, w]``."""
    q_wxyz = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q_wxyz[..., 1:4], q_wxyz[..., 0:1]], axis=-1)


def quats_to_rotvecs(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) of unit quaternions ``[w, x, y, z]`` (N, 4), angle in [0, pi]."""
    q = np.where(q_wxyz[:, :1] < 0.0, -q_wxyz, q_wxyz)
    v = q[:, 1:]
    s = np.linalg.norm(v, axis=1)
    angle = 2.0 * np.arctan2(s, q[:, 0])
    # angle / s -> 2 / w as s -> 0 (the first-order series)
    factor = np.where(s > 1e-12, angle / np.where(s > 1e-12, s, 1.0), 2.0 / q[:, 0])
    return v * factor[:, None]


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


def quats_to_rots(q: np.ndarray) -> np.ndarray:
    """Vectorised :func:`quat_to_rot` for an (N, 4) array of ``[w, x, y, z]``."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    r = np.empty((len(q), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - w * z)
    r[:, 0, 2] = 2 * (x * z + w * y)
    r[:, 1, 0] = 2 * (x * y + w * z)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - w * x)
    r[:, 2, 0] = 2 * (x * z - w * y)
    r[:, 2, 1] = 2 * (y * z + w * x)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def rots_to_quats(r: np.ndarray) -> np.ndarray:
    """Vectorised :func:`rot_to_quat` for an (N, 3, 3) array."""
    return np.array([rot_to_quat(m) for m in np.asarray(r, dtype=float)]).reshape(-1, 4)



def rots_to_quats_scipy(r: np.ndarray) -> np.ndarray:
    """:func:`rots_to_quats` by scipy's algorithm, w >= 0: the simulator generates its truth and VO
    with it. The two agree to 1 ulp but not bit for bit, and simulated datasets keep their values."""
    from scipy.spatial.transform import Rotation  # scipy only where this is called

    q = quat_xyzw_to_wxyz(Rotation.from_matrix(np.asarray(r, dtype=float)).as_quat())
    return np.where(q[:, :1] < 0.0, -q, q)


def quats_to_rots_scipy(q: np.ndarray) -> np.ndarray:
    """:func:`quats_to_rots` by scipy's algorithm (the simulator's; see :func:`rots_to_quats_scipy`)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(quat_wxyz_to_xyzw(q)).as_matrix()

# ---------------------------------------------------------------- Euler angles (reporting only)


def rot_to_rpy(r: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw [rad] of ``R_WB = Rz(yaw) Ry(pitch) Rx(roll)`` (ZYX, as the paper's Table 2)."""
    roll = np.arctan2(r[2, 1], r[2, 2])
    pitch = np.arcsin(np.clip(-r[2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[1, 0], r[0, 0])
    return np.array([roll, pitch, yaw])


def rots_to_rpy(r: np.ndarray) -> np.ndarray:
    """Vectorised :func:`rot_to_rpy` for (N, 3, 3); returns (N, 3) [rad]."""
    r = np.asarray(r, dtype=float)
    roll = np.arctan2(r[:, 2, 1], r[:, 2, 2])
    pitch = np.arcsin(np.clip(-r[:, 2, 0], -1.0, 1.0))
    yaw = np.arctan2(r[:, 1, 0], r[:, 0, 0])
    return np.stack([roll, pitch, yaw], axis=1)


def rpy_to_rot(rpy: np.ndarray) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` from roll, pitch, yaw [rad]."""
    cr, sr = np.cos(rpy[0]), np.sin(rpy[0])
    cp, sp = np.cos(rpy[1]), np.sin(rpy[1])
    cy, sy = np.cos(rpy[2]), np.sin(rpy[2])
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def rotation_with_z_along(z_axis: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit ``z_axis`` (the other two: any right-handed pair)."""
    z = np.asarray(z_axis, dtype=float)
    z = z / np.linalg.norm(z)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


# ---------------------------------------------------------------- poses


def make_pose(r: np.ndarray, p: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a rotation and a translation."""
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = p
    return t


def pose_inv(t: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform."""
    r = t[:3, :3]
    return make_pose(r.T, -r.T @ t[:3, 3])
