"""Stillness anywhere (docs/design.md 5.5): the causal detector, the updates while still, and
that they stay out of motion.

The detector's defaults (window 0.5 s, factor 3, |f| tolerance 0.05 m/s^2, max speed 0.5 m/s,
2 sigmas) were chosen on the still-after-motion case with seeds 0-2, BROAD trials 01 and 10, and
the IMU-only short flight seeds 0-1; the tests below use other seeds and trials."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from uavpose.aiding.still import StillFloor, plan_stillness, still_mask, still_update_rows, stillness_enabled
from uavpose.config import Config, ImuConfig, StillConfig
from uavpose.dataset import Calibration, Dataset, ImuStream
from uavpose.errors import ConfigError
from uavpose.pipeline import run_pipeline
from uavpose.sim.config import TrajectoryConfig
from uavpose.sim.scenarios import default_config, simulate

BROAD = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "imu_mag_broad"

# 6 s still (alignment), a 3 s move of ~2 m with a 30 deg turn, then 66 s still.
STILL_AFTER_MOTION = TrajectoryConfig(
    duration_s=76.0, static_s=6.0, takeoff_end_s=11.0,
    speed_knots=((0.0, 0.0), (7.0, 0.0), (8.0, 1.0), (9.0, 1.0), (10.0, 0.0)),
    yaw_knots_deg=((0.0, 30.0), (7.0, 30.0), (10.0, 60.0)))


def still_after_motion(seed: int) -> Dataset:
    cfg = dataclasses.replace(default_config("paper-outdoor"), trajectory=STILL_AFTER_MOTION)
    return dataclasses.replace(simulate("paper-outdoor", seed, config=cfg), vo=None, range=None)


def still_drift(res, t0: float) -> float:
    p = res.p_WB[res.t_s >= t0]
    return float(np.linalg.norm(p - p[0], axis=1).max())


def accepted_times(res) -> np.ndarray:
    return np.array([i.t_s for i in res.innovations if i.kind == "still_velocity" and i.accepted])


def quiet_imu(n: int, rate: float, rng, sigma_a=0.01, sigma_g=0.001) -> ImuStream:
    t = np.arange(n) / rate
    return ImuStream(t, rng.normal(0.0, sigma_g, (n, 3)), np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, sigma_a, (n, 3)))


def test_detector_is_causal_and_sees_motion():
    rng = np.random.default_rng(11)
    imu = quiet_imu(2000, 200.0, rng)
    imu.acc_m_s2[800:1000, 0] += 1.0 * np.sin(np.linspace(0, 2 * np.pi, 200))  # a push of 1 s
    imu.gyro_rad_s[1200:1300, 2] += 0.2  # a turn
    cfg = Config()
    floor = StillFloor(0.01 * np.sqrt(3), 0.001 * np.sqrt(3), 9.81, np.zeros(3), "test")
    mask, gyro_mean = still_mask(imu, floor, cfg)
    assert mask[500:800].all() and mask[1100:1200].all() and mask[1500:].all()
    assert not mask[810:1000].any() and not mask[1201:1300].any()  # from the first moving sample on
    assert not mask[:99].any()  # no verdict before a full window
    np.testing.assert_allclose(gyro_mean[700], imu.gyro_rad_s[601:701].mean(axis=0))
    later = ImuStream(imu.t_s.copy(), imu.gyro_rad_s.copy(), imu.acc_m_s2.copy())
    later.acc_m_s2[600:] += 3.0  # what comes later does not change the verdict before
    np.testing.assert_array_equal(still_mask(later, floor, cfg)[0][:600], mask[:600])
    rows = still_update_rows(imu.t_s, mask, 2.0, 0.1)
    gaps = np.diff(imu.t_s[rows])
    assert mask[rows].all() and imu.t_s[rows[0]] > 2.0 and np.median(gaps) == pytest.approx(0.1)  # one per period
    assert len(rows) == len(np.unique(np.floor((imu.t_s[rows] - 2.0) / 0.1 + 1e-6)))


def test_enabled_by_default_only_when_position_unaided():
    cfg = Config()
    assert stillness_enabled(cfg, has_vo=False, has_range=False)[0]
    assert not stillness_enabled(cfg, has_vo=True, has_range=False)[0]
    assert not stillness_enabled(cfg, has_vo=False, has_range=True)[0]
    assert stillness_enabled(Config(still=StillConfig(mode="on")), True, True)[0]
    assert not stillness_enabled(Config(still=StillConfig(mode="off")), False, False)[0]
    with pytest.raises(ConfigError, match="still.mode"):
        StillConfig(mode="sometimes")
    with pytest.raises(ConfigError, match="still.window_s"):
        StillConfig(window_s=0.0)


def test_still_60_s_after_a_short_motion_drifts_less_than_20_cm():
    ds = still_after_motion(7)
    on = run_pipeline(ds, Config())
    off = run_pipeline(ds, Config(still=StillConfig(mode="off")))
    assert still_drift(on, 11.0) < 0.2
    assert still_drift(off, 11.0) > 1.0  # the INS alone: the test can fail
    c = on.counts["zupt"]
    assert c.read == c.used + c.gated + c.unused + c.late + c.dropped and c.used >= 600  # 66 s at 10 Hz
    t = accepted_times(on)
    v_true = np.linalg.norm(ds.truth.v_WB, axis=1)
    assert np.interp(t, ds.truth.t_s, v_true).max() < 0.01 and not ((t > 7.2) & (t < 10.0)).any()  # none in the move
    assert on.stillness["enabled"] and on.stillness["floor_from"] == "alignment window"
    assert "still_rate" in on.update_counts and on.update_counts["still_rate"]["accepted"] > 0


@pytest.mark.slow
def test_never_in_motion_on_a_simulated_flight():
    """Forced on in an aided flight: updates only while the truth is at rest (the alignment's end
    and the hover after the climb), and there they help; IMU-only (on by default): the same."""
    ds = simulate("short-flight", 5)
    v_true = np.linalg.norm(ds.truth.v_WB, axis=1)
    on = run_pipeline(ds, Config(still=StillConfig(mode="on")))
    off = run_pipeline(ds, Config(still=StillConfig(mode="off")))
    t = accepted_times(on)
    assert len(t) and np.interp(t, ds.truth.t_s, v_true).max() < 0.01

    def err(r, t_s):
        k = np.searchsorted(r.t_s, t_s)
        p = np.column_stack([np.interp(r.t_s[k], ds.truth.t_s, ds.truth.p_WB[:, i]) for i in range(3)])
        return np.linalg.norm(r.p_WB[k] - p, axis=1)

    after = np.arange(t.max(), t.max() + 2.0, 0.1)  # the two seconds after the hover's updates
    assert np.mean(err(on, after)) < np.mean(err(off, after))
    unaided = dataclasses.replace(ds, vo=None, range=None)
    t = accepted_times(run_pipeline(unaided, Config()))
    assert len(t) and np.interp(t, ds.truth.t_s, v_true).max() < 0.01


def test_default_leaves_an_aided_run_unchanged():
    ds = simulate("short-flight", 5)
    res = run_pipeline(ds, Config())
    off = run_pipeline(ds, Config(still=StillConfig(mode="off")))
    assert res.counts["zupt"].read == 0 and not res.stillness["enabled"]
    np.testing.assert_array_equal(res.p_WB, off.p_WB)


def test_floor_from_noise_densities_after_an_in_motion_alignment():
    rng = np.random.default_rng(3)
    imu = quiet_imu(1000, 200.0, rng)
    plan = plan_stillness(imu, Config(), (0.0, 1.0, True), np.zeros(3), 1.0, False, False)
    assert plan.floor.source == "noise densities" and plan.rows.size


@pytest.mark.slow
@pytest.mark.data
@pytest.mark.parametrize("name", ["06_undisturbed_fast_rotation_A", "15_undisturbed_fast_translation_A"])
def test_real_still_part_drifts_less_than_20_cm(name):
    path = BROAD / f"{name}.csv"
    if not path.exists():
        pytest.skip(f"real data {path} absent")
    d = np.genfromtxt(path, delimiter=",", names=True)
    imu = ImuStream(d["t_s"], np.column_stack([d["gyr_x"], d["gyr_y"], d["gyr_z"]]),
                    np.column_stack([d["acc_x"], d["acc_y"], d["acc_z"]]))
    ds = Dataset(imu=imu, calib=Calibration())
    cfg = Config(imu=ImuConfig(rate_hz=2000.0 / 7.0, accelerometer_noise_density=3.5e-3, gyroscope_noise_density=1.0e-4))
    t_move = float(d["t_s"][np.argmax(d["movement"] > 0)])
    for mode, check in (("auto", lambda x: x < 0.2), ("off", lambda x: x > 1.0)):
        res = run_pipeline(ds, dataclasses.replace(cfg, still=StillConfig(mode=mode)), align_window=(0.0, 5.0))
        sel = res.t_s < t_move - 3.0  # the rest phase (trials hand-touched just before the movement)
        p = res.p_WB[sel]
        assert check(float(np.linalg.norm(p - p[0], axis=1).max())), mode
