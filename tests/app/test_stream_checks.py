"""The stream checks behind a run's warnings: a VO too short or off the IMU's clock, an IMU axis
clipped at its limit; and range limits no reading could pass."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.app.stream_checks import CLIP_RUN, clipped_axes, held_runs, vo_coverage_problem, vo_outside_imu
from uavpose.dataset import Calibration, Dataset, ImuStream, VoStream
from uavpose.errors import InputError


def _dataset(n: int = 400, vo_t=None, acc_clip: float | None = None) -> Dataset:
    rng = np.random.default_rng(1)
    t = np.arange(n) / 200.0
    gyro = 0.01 * rng.standard_normal((n, 3))
    acc = np.array([0.0, 0.0, 9.81]) + 0.5 * np.sin(t)[:, None] * [3.0, 0.0, 2.0] + 0.01 * rng.standard_normal((n, 3))
    if acc_clip is not None:
        acc = np.clip(acc, -acc_clip, acc_clip)
    vo = None
    if vo_t is not None:
        m = len(vo_t)
        vo = VoStream(np.asarray(vo_t, float), np.zeros((m, 3)), np.tile([1.0, 0.0, 0.0, 0.0], (m, 1)))
    return Dataset(imu=ImuStream(t, gyro, acc), calib=Calibration(), vo=vo)


def test_held_runs_counts_samples_and_the_longest_run():
    assert held_runs(np.array([1.0, 2.0, 2.0, 0.0, 2.0, 2.0, 2.0]), 2.0) == (5, 3)
    assert held_runs(np.array([1.0, 0.0]), 2.0) == (0, 0)


def test_a_clipped_accelerometer_axis_is_named_and_a_noisy_one_is_not():
    assert clipped_axes(_dataset()) == []
    found = clipped_axes(_dataset(acc_clip=10.3))
    assert len(found) == 1 and "accelerometer's z axis is held at 10.3 m/s^2" in found[0]
    run = int(found[0].split("up to ")[1].split(" ")[0])
    assert run >= CLIP_RUN


def test_a_constant_axis_is_not_called_clipped():
    ds = _dataset()
    still = Dataset(imu=ImuStream(ds.imu.t_s, np.zeros((len(ds.imu), 3)), ds.imu.acc_m_s2), calib=Calibration())
    assert clipped_axes(still) == []


def test_vo_coverage_names_a_single_pose_and_a_vo_off_the_imu_clock():
    assert vo_coverage_problem(_dataset(vo_t=[0.5])).startswith("it has a single pose")
    off = _dataset(vo_t=100.0 + np.arange(10) * 0.04)
    assert vo_outside_imu(off) == 10 and "lie outside the IMU's [0.00, 2.00] s" in vo_coverage_problem(off)
    part = _dataset(vo_t=1.9 + np.arange(10) * 0.04)
    assert vo_outside_imu(part) == 7 and vo_coverage_problem(part) is None
    assert vo_coverage_problem(_dataset()) is None


@pytest.mark.parametrize("lo, hi", [(6.0, 0.2), (1.0, 1.0), (-0.1, 4.0), (0.2, float("nan")), (0.2, float("inf"))])
def test_range_limits_no_reading_could_pass_are_refused(lo, hi):
    with pytest.raises(InputError, match="min_range .* max_range .* must be finite with 0 <= min_range < max_range"):
        Calibration(range_min_m=lo, range_max_m=hi)
