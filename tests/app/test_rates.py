"""The IMU's nominal rate for a run: declared when the stamps agree, measured when they do not,
the config's own when it sets one (with a warning when the stamps disagree)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uavpose.app.rates import measured_rate_hz, resolve_imu_rate
from uavpose.cli import main
from uavpose.config import Config
from uavpose.dataset import Calibration, Dataset, ImuStream
from uavpose.io import write_asl


def _still(rate_hz: float, seconds: float = 20.0, jitter: float = 0.0) -> Dataset:
    n = int(seconds * rate_hz)
    rng = np.random.default_rng(3)
    t = np.arange(n) / rate_hz + jitter / rate_hz * rng.uniform(-1, 1, n)
    gyro = np.array([0.001, -0.002, 0.0015]) + 1e-4 * rng.standard_normal((n, 3))
    acc = np.array([0.0, 0.0, 9.81]) + 1e-3 * rng.standard_normal((n, 3))
    return Dataset(imu=ImuStream(t, gyro, acc), calib=Calibration(), t0_ns=10**18)


def test_the_measured_rate_is_the_median_interval_and_survives_jitter():
    assert measured_rate_hz(_still(30.0, jitter=0.2).imu.t_s) == pytest.approx(30.0, rel=0.02)
    assert np.isnan(measured_rate_hz(np.array([1.0])))


def test_a_declared_rate_the_stamps_agree_with_is_kept_as_it_is():
    cfg, info = resolve_imu_rate(Config(), _still(200.0, jitter=0.01), False, "filter default")
    assert cfg.imu.rate_hz == 200.0 and info["source"] == "filter default" and info["warning"] is None


def test_a_default_far_from_the_stamps_is_replaced_quietly_and_a_recording_s_loudly():
    cfg, info = resolve_imu_rate(Config(), _still(30.0), False, "filter default")
    assert cfg.imu.rate_hz == pytest.approx(30.0) and info["source"].startswith("measured") and info["warning"] is None
    cfg, info = resolve_imu_rate(Config(), _still(30.0), False, "the recording's IMU calibration")
    assert cfg.imu.rate_hz == pytest.approx(30.0) and "says 200 Hz but the stamps give 30 Hz" in info["warning"]


def test_a_rate_the_config_sets_stays_with_a_warning_when_far():
    cfg, info = resolve_imu_rate(Config(), _still(30.0), True, "config file c.yaml")
    assert cfg.imu.rate_hz == 200.0 and "config's rate_hz 200 Hz is far from the stamps' 30 Hz" in info["warning"]
    cfg, info = resolve_imu_rate(Config(), _still(190.0), True, "config file c.yaml")
    assert cfg.imu.rate_hz == 200.0 and info["warning"] is None


@pytest.mark.slow
def test_a_30_hz_imu_is_not_flagged_as_gaps(tmp_path: Path, capsys):
    rec = tmp_path / "rec"
    write_asl(_still(30.0, seconds=30.0), rec)
    assert main(["run", str(rec), "--out", str(tmp_path / "out")]) == 0
    s = json.loads((tmp_path / "out/summary.json").read_text())
    assert s["output"]["imu_gaps"] == 0 and s["imu_rate"]["rate_hz"] == pytest.approx(30.0)
