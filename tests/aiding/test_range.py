"""uavpose.aiding.range: which range readings are valid, the consistency gate against spurious
echoes, and what each reading is counted as."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.aiding.counts import StreamCounts
from uavpose.aiding.range import RangeAiding
from uavpose.config import Config
from uavpose.dataset import Calibration
from uavpose.filter.eskf import Eskf, NominalState


def _filter(z_m: float = 2.0, vz_m_s: float = 0.0) -> Eskf:
    x = NominalState(np.array([0.0, 0.0, z_m]), np.array([1.0, 0, 0, 0]), np.array([0.0, 0.0, vz_m_s]),
                     np.zeros(3), np.zeros(3))
    return Eskf(x, np.diag(np.full(15, 1e-4)), 0.0, np.zeros(3), np.array([0.0, 0.0, 9.81]))


def _down() -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # +z_R points down
    return T


@pytest.fixture()
def aiding() -> RangeAiding:
    return RangeAiding(Config(), Calibration(T_BR=_down(), range_min_m=0.2, range_max_m=7.0), 0.0, True)


def test_validity_reach_and_tilt(aiding):
    kf = _filter()
    assert aiding.valid(kf, 2.0)
    assert not aiding.valid(kf, float("nan")) and not aiding.valid(kf, 0.1) and not aiding.valid(kf, 8.0)
    tilted = _filter()
    tilted.x = NominalState(tilted.x.p_WB, np.array([np.cos(0.2), np.sin(0.2), 0, 0]), tilted.x.v_WB,
                            tilted.x.b_a, tilted.x.b_g)  # 23 deg roll, beyond max_tilt_rad
    assert not aiding.valid(tilted, 2.0)


def test_an_isolated_echo_is_gated_and_a_consistent_reading_fused(aiding):
    kf, c = _filter(), StreamCounts()
    x0 = kf.x.as_vector().copy()
    assert aiding.fuse(kf, 0.0, 2.0, c) is None  # no valid reading before it
    assert aiding.fuse(kf, 0.1, 3.5, c) is None  # 1.5 m from the one before: an echo
    assert aiding.fuse(kf, 0.2, 2.0, c) is None  # 1.5 m from the echo
    assert c.gated == 3 and c.used == 0 and np.array_equal(kf.x.as_vector(), x0)
    h = aiding.fuse(kf, 0.3, 2.005, c)
    assert c.used == 1 and h == pytest.approx(2.005, abs=1e-9)  # level, no lever arm
    assert not np.array_equal(kf.x.as_vector(), x0)


def test_the_gate_allows_the_vertical_speed(aiding):
    kf, c = _filter(vz_m_s=2.0), StreamCounts()
    aiding.fuse(kf, 0.0, 2.0, c)
    assert aiding.consistent(kf, aiding.last_valid, 0.1, 2.3, 0.15)  # 0.3 m in 0.1 s at 2 m/s
    assert not aiding.consistent(kf, aiding.last_valid, 0.1, 2.5, 0.15)
    assert not aiding.consistent(kf, aiding.last_valid, 0.5, 2.0, 0.15)  # the previous one is too old


def test_invalid_readings_are_counted_unused_and_reset_the_gate(aiding):
    kf, c = _filter(), StreamCounts()
    aiding.fuse(kf, 0.0, 2.0, c)
    aiding.fuse(kf, 0.1, float("nan"), c)
    assert c.unused == 1 and aiding.last_valid is None
    assert aiding.fuse(kf, 0.2, 2.0, c) is None and c.gated == 2  # the first had none before it either


def test_a_stuck_sensor_is_detected_and_not_used_until_it_changes(aiding):
    kf, c = _filter(), StreamCounts()
    for k in range(5):  # 0.4 s of the same value: not yet stuck
        aiding.fuse(kf, 0.1 * k, 2.0, c)
    assert aiding.stuck_at == [] and c.unused == 0
    aiding.fuse(kf, 0.5, 2.0, c)
    assert aiding.stuck_at == [0.5] and c.unused == 1
    aiding.fuse(kf, 0.6, 2.0, c)
    assert aiding.stuck_at == [0.5] and c.unused == 2  # one detection per episode
    assert aiding.fuse(kf, 0.7, 2.004, c) is not None  # it changed: used again


def test_an_update_the_filter_refuses_is_counted_dropped_and_changes_nothing():
    from uavpose.aiding.counts import fuse_or_refuse

    kf, c = _filter(), StreamCounts()
    x0, P0 = kf.x.as_vector().copy(), kf.P.copy()
    H = np.zeros((1, 15))
    H[0, 2] = 1.0
    assert fuse_or_refuse(kf, (np.array([np.nan]), H, np.eye(1)), "range_height", c) is None
    assert fuse_or_refuse(kf, (np.array([0.1]), H, -np.eye(1)), "range_height", c) is None  # S not PD
    assert c.dropped == 2 and np.array_equal(kf.x.as_vector(), x0) and np.array_equal(kf.P, P0)
    assert fuse_or_refuse(kf, (np.array([0.001]), H, 1e-4 * np.eye(1)), "range_height", c).accepted
