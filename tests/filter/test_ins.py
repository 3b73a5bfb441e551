"""Strapdown mechanization against analytic motions (DESIGN.md section 4).

Noise-free IMU samples from :mod:`uavpose.sim.trajectory`. The bounds are the measured errors
(200 Hz, numbers in each test's docstring) with a margin below 2x, and the convergence tests
check that the method is second order: halving dt divides the error by about 4.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uavpose.dataset import Dataset
from uavpose.errors import InputError
from uavpose.geometry import quat_to_rot, quat_wxyz_to_xyzw, so3_log
from uavpose.filter.ins import Increments, InsState, ins_step, propagate_ins
from uavpose.sim.trajectory import circle, coning, constant_rate

G_W = np.array([0.0, 0.0, -9.81])


def _errors(ds: Dataset, b_g: np.ndarray | None = None, b_a: np.ndarray | None = None,
            gyro_offset: np.ndarray | None = None, acc_offset: np.ndarray | None = None) -> tuple[float, float, float]:
    """Max attitude [rad], position [m] and velocity [m/s] error of INS alone along the truth."""
    tr, imu = ds.truth, ds.imu
    gyro = imu.gyro_rad_s + (0 if gyro_offset is None else gyro_offset)
    acc = imu.acc_m_s2 + (0 if acc_offset is None else acc_offset)
    p, q, v = propagate_ins(
        InsState(tr.p_WB[0], tr.q_WB[0], tr.v_WB[0]), imu.t_s, gyro, acc,
        np.zeros(3) if b_g is None else b_g, np.zeros(3) if b_a is None else b_a, G_W,
    )
    err = Rotation.from_quat(quat_wxyz_to_xyzw(q)).inv() * Rotation.from_quat(quat_wxyz_to_xyzw(tr.q_WB))
    att = float(err.magnitude().max())
    return att, float(np.abs(p - tr.p_WB).max()), float(np.abs(v - tr.v_WB).max())


def test_constant_rate_attitude_is_exact_and_position_second_order() -> None:
    """Constant body rate (0.1, -0.2, 0.3) rad/s, constant velocity, 10 s at 200 Hz.

    Measured: attitude 6e-15 rad (trapezoid increments are exact, the coning term vanishes),
    position 6.1e-5 m, velocity 1.2e-5 m/s (the rotating specific force, integrated at O(dt^2))."""
    att, pos, vel = _errors(constant_rate())
    assert att < 1e-12
    assert pos < 1e-4
    assert vel < 2e-5


def test_constant_rate_with_known_biases_equals_bias_free() -> None:
    """Biases handed to propagate_ins are removed from the samples before integrating."""
    ds = constant_rate(duration_s=2.0)
    b_g, b_a = np.array([0.01, -0.02, 0.005]), np.array([0.1, 0.05, -0.2])
    ref = _errors(ds)
    biased = _errors(ds, b_g=b_g, b_a=b_a, gyro_offset=b_g, acc_offset=b_a)
    np.testing.assert_allclose(biased, ref, rtol=1e-6, atol=1e-12)
    # and an uncompensated gyro bias does show up: 0.01 rad/s over 2 s is about 0.02 rad
    att_unc, _, _ = _errors(ds, gyro_offset=b_g)
    assert 0.9 * np.linalg.norm(b_g) * 2.0 < att_unc < 1.1 * np.linalg.norm(b_g) * 2.0


def test_coning_motion() -> None:
    """Coning at rest: half angle 0.1 rad, 1 Hz cone, 10 s at 200 Hz.

    Measured: attitude 5.1e-5 rad (drift about the cone axis from the trapezoid increments of
    sampled rates), position 4.0e-3 m, velocity 8.0e-4 m/s."""
    att, pos, vel = _errors(coning())
    assert att < 7e-5
    assert pos < 6e-3
    assert vel < 1.2e-3


def test_coning_correction_halves_the_drift() -> None:
    """The two-sample coning term (DESIGN.md 4.2) must reduce the drift; with the opposite sign it
    would grow. Measured at 200 Hz: 5.13e-5 rad with, 1.02e-4 rad without."""
    ds = coning()
    tr, imu = ds.truth, ds.imu

    def final_attitude_error(with_coning: bool) -> float:
        s, prev = InsState(tr.p_WB[0], tr.q_WB[0], tr.v_WB[0]), Increments.zero()
        for k in range(1, len(imu.t_s)):
            s, inc = ins_step(s, prev, imu.gyro_rad_s[k - 1], imu.acc_m_s2[k - 1], imu.gyro_rad_s[k],
                              imu.acc_m_s2[k], float(imu.t_s[k] - imu.t_s[k - 1]), G_W)
            prev = inc if with_coning else Increments.zero()
        return float(np.linalg.norm(so3_log(quat_to_rot(s.q_WB).T @ quat_to_rot(tr.q_WB[-1]))))

    with_c, without_c = final_attitude_error(True), final_attitude_error(False)
    assert with_c < 0.6 * without_c


def test_circle_at_constant_speed() -> None:
    """Level 2 m circle at 1 m/s, 20 s at 200 Hz (the paper's IMU circle).

    Measured: attitude 6e-15 rad, position 2.1e-5 m, velocity 2.1e-6 m/s."""
    att, pos, vel = _errors(circle())
    assert att < 1e-12
    assert pos < 4e-5
    assert vel < 4e-6


@pytest.mark.parametrize(
    "make, index",
    [
        (lambda hz: constant_rate(duration_s=5.0, rate_hz=hz), 1),
        (lambda hz: coning(duration_s=5.0, rate_hz=hz), 0),
        (lambda hz: circle(duration_s=10.0, rate_hz=hz), 1),
    ],
    ids=["constant_rate-position", "coning-attitude", "circle-position"],
)
def test_second_order_convergence(make, index: int) -> None:
    """Halving dt divides the dominant error by about 4 (the mechanization is second order)."""
    e100 = _errors(make(100.0))[index]
    e200 = _errors(make(200.0))[index]
    assert 3.5 < e100 / e200 < 4.5


@pytest.mark.parametrize("dt", [0.0, -0.005, float("nan")])
def test_non_positive_dt_is_an_input_error(dt: float) -> None:
    s = InsState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    z = np.zeros(3)
    with pytest.raises(InputError, match="time step must be positive"):
        ins_step(s, Increments.zero(), z, z, z, z, dt, G_W)


def test_propagate_ins_refuses_repeated_time() -> None:
    t = np.array([0.0, 0.005, 0.005, 0.01])
    gyro = np.zeros((4, 3))
    acc = np.tile([0.0, 0.0, 9.81], (4, 1))
    s = InsState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    with pytest.raises(InputError):
        propagate_ins(s, t, gyro, acc, np.zeros(3), np.zeros(3), G_W)


def test_level_rest_stays_at_rest() -> None:
    """A level IMU at rest reads +g on z (DESIGN.md section 2) and must not move."""
    n = 401
    t = np.arange(n) / 200.0
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    p, q, v = propagate_ins(InsState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3)), t, np.zeros((n, 3)), acc,
                            np.zeros(3), np.zeros(3), G_W)
    assert np.abs(p).max() < 1e-12 and np.abs(v).max() < 1e-12
    np.testing.assert_allclose(q, np.tile([1.0, 0, 0, 0], (n, 1)), atol=0)
