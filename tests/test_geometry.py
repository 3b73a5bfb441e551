"""SO(3) and quaternion helpers against scipy's Rotation and numeric derivatives (DESIGN.md section 2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from uavpose.geometry import (
    make_pose,
    pose_inv,
    quat_conj,
    quat_exp,
    quat_mul,
    quat_normalize,
    quat_to_rot,
    quat_to_rotvec,
    quat_wxyz_to_xyzw,
    quat_xyzw_to_wxyz,
    quats_mul,
    quats_to_rots,
    quats_to_rots_scipy,
    right_jacobian,
    right_jacobian_inv,
    rot_to_quat,
    rot_to_rpy,
    rots_to_quats,
    rots_to_quats_scipy,
    rots_to_rpy,
    rpy_to_rot,
    skew,
    so3_exp,
    so3_log,
    vee,
    wrap_angle,
)

RNG_SEED = 20170601


def _rng() -> np.random.Generator:
    return np.random.default_rng(RNG_SEED)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _scipy_quat_wxyz(r: Rotation) -> np.ndarray:
    q = r.as_quat()  # scalar-last
    q = np.r_[q[3], q[:3]]
    return -q if q[0] < 0 else q


def _same_quat(q: np.ndarray, p: np.ndarray, atol: float) -> bool:
    """Equal as rotations (q and -q are the same rotation)."""
    return min(np.abs(q - p).max(), np.abs(q + p).max()) < atol


# ---------------------------------------------------------------- skew / vee


def test_skew_is_cross_product_and_vee_inverts_it() -> None:
    rng = _rng()
    for _ in range(20):
        a, b = rng.normal(size=3), rng.normal(size=3)
        np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), rtol=0, atol=1e-14)
        np.testing.assert_array_equal(skew(a), -skew(a).T)
        np.testing.assert_array_equal(vee(skew(a)), a)


def test_skew_matches_design_section_2_layout() -> None:
    # DESIGN.md section 2: [[0, -a_z, a_y], [a_z, 0, -a_x], [-a_y, a_x, 0]] (not the paper's (P20))
    np.testing.assert_array_equal(skew(np.array([1.0, 2.0, 3.0])), [[0, -3, 2], [3, 0, -1], [-2, 1, 0]])


# ---------------------------------------------------------------- Exp / Log


def _rotvecs_generic(rng: np.random.Generator, n: int) -> np.ndarray:
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return axes * rng.uniform(1e-3, np.pi - 1e-3, size=(n, 1))


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-9, 1e-8, 3e-8, 1e-6, 1e-3, 0.5, 2.0, 3.0])
def test_so3_exp_matches_scipy_small_and_generic(angle: float) -> None:
    rng = _rng()
    for _ in range(5):
        phi = _unit(rng.normal(size=3)) * angle
        np.testing.assert_allclose(so3_exp(phi), Rotation.from_rotvec(phi).as_matrix(), rtol=0, atol=2e-15)


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-9, 1e-8, 3e-8, 1e-6, 1e-3, 0.5, 2.0, 3.0, np.pi - 1e-6])
def test_so3_log_inverts_exp(angle: float) -> None:
    rng = _rng()
    for _ in range(5):
        phi = _unit(rng.normal(size=3)) * angle
        r = so3_exp(phi)
        np.testing.assert_allclose(so3_log(r), phi, rtol=0, atol=5e-15 if angle < 3 else 1e-10)
        np.testing.assert_allclose(so3_log(r), Rotation.from_matrix(r).as_rotvec(), rtol=0, atol=1e-10)


@pytest.mark.parametrize("eps", [1e-9, 1e-7, 1e-5])
def test_so3_log_near_pi(eps: float) -> None:
    """Angles pi - eps: Log must return the same rotation vector (not its antipode)."""
    rng = _rng()
    for _ in range(20):
        phi = _unit(rng.normal(size=3)) * (np.pi - eps)
        r = Rotation.from_rotvec(phi).as_matrix()
        log = so3_log(r)
        assert np.linalg.norm(log) <= np.pi + 1e-12
        # the angle is recovered to ~1e-15 absolute; the axis to ~ulp/eps at worst (conditioning at pi)
        assert abs(np.linalg.norm(log) - (np.pi - eps)) < 1e-12
        np.testing.assert_allclose(log, phi, rtol=0, atol=1e-9)
        np.testing.assert_allclose(so3_exp(log), r, rtol=0, atol=1e-14)


def test_so3_log_at_exactly_pi_returns_an_equivalent_vector() -> None:
    for axis in np.eye(3).tolist() + [_unit(np.array([1.0, -2.0, 0.5])).tolist()]:
        phi = np.pi * np.asarray(axis)
        r = so3_exp(phi)
        log = so3_log(r)
        assert abs(np.linalg.norm(log) - np.pi) < 1e-8
        assert min(np.abs(log - phi).max(), np.abs(log + phi).max()) < 1e-7
        np.testing.assert_allclose(so3_exp(log), r, rtol=0, atol=1e-14)


def test_so3_log_generic_against_scipy() -> None:
    rng = _rng()
    for phi in _rotvecs_generic(rng, 200):
        r = Rotation.from_rotvec(phi).as_matrix()
        np.testing.assert_allclose(so3_log(r), phi, rtol=0, atol=1e-13)


# ---------------------------------------------------------------- quaternions


def test_quat_exp_matches_so3_exp() -> None:
    rng = _rng()
    for angle in [0.0, 1e-10, 1e-6, 1e-4, 1e-3, 0.3, 3.0]:
        phi = _unit(rng.normal(size=3)) * angle
        q = quat_exp(phi)
        assert abs(np.linalg.norm(q) - 1.0) < 1e-15
        np.testing.assert_allclose(quat_to_rot(q), so3_exp(phi), rtol=0, atol=2e-15)
        np.testing.assert_allclose(q, _scipy_quat_wxyz(Rotation.from_rotvec(phi)), rtol=0, atol=1e-15)


def test_quat_to_rot_matches_scipy_scalar_last() -> None:
    rng = _rng()
    for _ in range(100):
        q = quat_normalize(rng.normal(size=4))
        r_ref = Rotation.from_quat(quat_wxyz_to_xyzw(q)).as_matrix()
        np.testing.assert_allclose(quat_to_rot(q), r_ref, rtol=0, atol=1e-15)


def test_quat_mul_matches_rotation_composition() -> None:
    rng = _rng()
    for _ in range(100):
        q, p = quat_normalize(rng.normal(size=4)), quat_normalize(rng.normal(size=4))
        rq = Rotation.from_quat(quat_wxyz_to_xyzw(q))
        rp = Rotation.from_quat(quat_wxyz_to_xyzw(p))
        qp = quat_mul(q, p)
        assert _same_quat(qp, _scipy_quat_wxyz(rq * rp), 1e-15)
        np.testing.assert_allclose(quat_to_rot(qp), quat_to_rot(q) @ quat_to_rot(p), rtol=0, atol=1e-15)
    # not commutative: q (x) p != p (x) q for generic rotations
    assert not _same_quat(quat_mul(q, p), quat_mul(p, q), 1e-6)


def test_quats_mul_is_quat_mul_row_by_row() -> None:
    rng = _rng()
    q = np.array([quat_normalize(rng.normal(size=4)) for _ in range(50)])
    p = np.array([quat_normalize(rng.normal(size=4)) for _ in range(50)])
    np.testing.assert_array_equal(quats_mul(q, p), np.array([quat_mul(a, b) for a, b in zip(q, p)]))
    np.testing.assert_array_equal(quats_mul(q, p[0]), np.array([quat_mul(a, p[0]) for a in q]))


def test_scipy_conversions_agree_with_ours() -> None:
    r = Rotation.random(50, random_state=4).as_matrix()
    q = rots_to_quats_scipy(r)
    assert (q[:, 0] >= 0).all()
    np.testing.assert_allclose(q, rots_to_quats(r), rtol=0, atol=1e-15)
    np.testing.assert_allclose(quats_to_rots_scipy(q), quats_to_rots(q), rtol=0, atol=1e-14)


def test_quat_conj_is_inverse() -> None:
    rng = _rng()
    q = quat_normalize(rng.normal(size=4))
    np.testing.assert_allclose(quat_mul(q, quat_conj(q)), [1, 0, 0, 0], rtol=0, atol=1e-15)


def test_quat_normalize_sign_and_norm() -> None:
    q = quat_normalize(np.array([-2.0, 1.0, 0.0, 0.0]))
    assert q[0] > 0
    assert abs(np.linalg.norm(q) - 1) < 1e-15


def _rotations_all_shepperd_branches(rng: np.random.Generator) -> list[np.ndarray]:
    """Random rotations plus ones with negative trace dominated by each diagonal entry."""
    rs = [Rotation.from_rotvec(v).as_matrix() for v in _rotvecs_generic(rng, 100)]
    for axis in np.eye(3):
        for angle in [np.pi - 1e-9, np.pi - 1e-3, 2.5, np.pi]:
            tilt = 0.05 * rng.normal(size=3)
            rs.append(Rotation.from_rotvec(_unit(axis + tilt) * angle).as_matrix())
    rs.append(np.eye(3))
    return rs


def test_rot_to_quat_round_trip_all_branches() -> None:
    rng = _rng()
    for r in _rotations_all_shepperd_branches(rng):
        q = rot_to_quat(r)
        assert q[0] >= 0.0
        assert abs(np.linalg.norm(q) - 1.0) < 1e-15
        np.testing.assert_allclose(quat_to_rot(q), r, rtol=0, atol=2e-15)
        assert _same_quat(q, _scipy_quat_wxyz(Rotation.from_matrix(r)), 1e-14)


def test_quat_to_rotvec_matches_scipy() -> None:
    rng = _rng()
    for phi in _rotvecs_generic(rng, 100):
        q = _scipy_quat_wxyz(Rotation.from_rotvec(phi))
        np.testing.assert_allclose(quat_to_rotvec(q), phi, rtol=0, atol=1e-13)
        np.testing.assert_allclose(quat_to_rotvec(-q), phi, rtol=0, atol=1e-13)  # sign-independent


def test_vectorised_conversions_equal_scalar() -> None:
    rng = _rng()
    q = np.array([quat_normalize(rng.normal(size=4)) for _ in range(30)])
    rs = quats_to_rots(q)
    for k in range(len(q)):
        np.testing.assert_array_equal(rs[k], quat_to_rot(q[k]))
    np.testing.assert_allclose(rots_to_quats(rs), q, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(quat_xyzw_to_wxyz(quat_wxyz_to_xyzw(q)), q)
    np.testing.assert_array_equal(quat_wxyz_to_xyzw(q)[:, 3], q[:, 0])


# ---------------------------------------------------------------- Jacobians


def _numeric_right_jacobian(phi: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Column i: Log(Exp(phi)^T Exp(phi + h e_i)) / h, central difference."""
    r0t = so3_exp(phi).T
    j = np.empty((3, 3))
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        j[:, i] = (so3_log(r0t @ so3_exp(phi + d)) - so3_log(r0t @ so3_exp(phi - d))) / (2 * h)
    return j


@pytest.mark.parametrize("angle", [0.0, 1e-7, 3e-6, 2e-5, 1e-3, 0.3, 1.5, 3.0])
def test_right_jacobian_against_numeric_derivative(angle: float) -> None:
    rng = _rng()
    for _ in range(5):
        phi = _unit(rng.normal(size=3)) * angle
        np.testing.assert_allclose(right_jacobian(phi), _numeric_right_jacobian(phi), rtol=0, atol=2e-9)


def test_right_jacobian_first_order_property() -> None:
    """Exp(phi + d) ~= Exp(phi) Exp(J_r d): the residual is O(|d|^2), the naive Exp(phi) Exp(d) is O(|d|)."""
    rng = _rng()
    phi = np.array([0.4, -1.1, 0.7])
    for scale in [1e-3, 1e-4]:
        d = scale * _unit(rng.normal(size=3))
        good = so3_log(so3_exp(phi).T @ so3_exp(phi + d)) - right_jacobian(phi) @ d
        naive = so3_log(so3_exp(phi).T @ so3_exp(phi + d)) - d
        assert np.linalg.norm(good) < 2 * scale**2
        assert np.linalg.norm(naive) > 0.1 * scale


@pytest.mark.parametrize("angle", [0.0, 1e-7, 9e-6, 2e-5, 1e-3, 0.3, 1.5, 3.0])
def test_right_jacobian_inv_is_inverse(angle: float) -> None:
    rng = _rng()
    for _ in range(5):
        phi = _unit(rng.normal(size=3)) * angle
        np.testing.assert_allclose(right_jacobian_inv(phi) @ right_jacobian(phi), np.eye(3), rtol=0, atol=1e-11)


# ---------------------------------------------------------------- Euler angles (reporting)


def test_rots_to_rpy_matches_scipy_zyx() -> None:
    rng = _rng()
    rs = Rotation.from_rotvec(_rotvecs_generic(rng, 200))
    ref = rs.as_euler("ZYX")[:, ::-1]  # scipy: [yaw, pitch, roll] for intrinsic Z-Y-X
    np.testing.assert_allclose(rots_to_rpy(rs.as_matrix()), ref, rtol=0, atol=1e-12)
    for k in range(10):
        np.testing.assert_allclose(rot_to_rpy(rs[k].as_matrix()), ref[k], rtol=0, atol=1e-12)


def test_rpy_to_rot_round_trip_and_scipy() -> None:
    rng = _rng()
    for _ in range(50):
        rpy = np.array([rng.uniform(-3, 3), rng.uniform(-1.5, 1.5), rng.uniform(-3, 3)])
        r = rpy_to_rot(rpy)
        np.testing.assert_allclose(r, Rotation.from_euler("ZYX", rpy[::-1]).as_matrix(), rtol=0, atol=1e-15)
        np.testing.assert_allclose(rot_to_rpy(r), rpy, rtol=0, atol=1e-12)


def test_wrap_angle_range() -> None:
    a = np.linspace(-20, 20, 1001)
    w = wrap_angle(a)
    assert (w >= -np.pi).all() and (w < np.pi).all()
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)


def test_pose_inverse() -> None:
    rng = _rng()
    t = make_pose(so3_exp(rng.normal(size=3)), rng.normal(size=3))
    np.testing.assert_allclose(t @ pose_inv(t), np.eye(4), atol=1e-15)


# ---------------------------------------------------------------- property tests

_finite = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(st.tuples(_finite, _finite, _finite), st.floats(min_value=0.0, max_value=np.pi - 1e-6))
def test_property_exp_log_round_trip(direction: tuple[float, float, float], angle: float) -> None:
    v = np.array(direction)
    if np.linalg.norm(v) < 1e-3:
        v = np.array([1.0, 0.0, 0.0])
    phi = _unit(v) * angle
    np.testing.assert_allclose(so3_log(so3_exp(phi)), phi, rtol=0, atol=1e-9)


@settings(max_examples=300, deadline=None)
@given(st.tuples(_finite, _finite, _finite, _finite))
def test_property_quat_rot_round_trip(comps: tuple[float, float, float, float]) -> None:
    q = np.array(comps)
    if np.linalg.norm(q) < 1e-3:
        q = np.array([1.0, 0.0, 0.0, 0.0])
    q = quat_normalize(q)
    q2 = rot_to_quat(quat_to_rot(q))
    assert _same_quat(q2, q, 1e-14)
    np.testing.assert_allclose(quat_to_rot(q2), quat_to_rot(q), rtol=0, atol=1e-14)
