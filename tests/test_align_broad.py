"""Coarse alignment on real 9-axis recordings: BROAD (Laidig et al. 2021), optical reference in ENU.

Each trial starts with >= 30 s of rest; magnetic north is on +y of the reference (declination 0).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uavpose.align import coarse_alignment, find_static_window
from uavpose.config import AlignConfig, Config, ImuConfig
from uavpose.dataset import ImuStream
from uavpose.geometry import quat_to_rot, rots_to_rpy, so3_log

BROAD = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "imu_mag_broad"
UNDISTURBED = ["01_undisturbed_slow_rotation_A", "06_undisturbed_fast_rotation_A",
               "10_undisturbed_slow_translation_A", "15_undisturbed_fast_translation_A"]
DISTURBED = ["28_disturbed_stationary_magnet_A", "33_disturbed_attached_magnet_2cm"]

# BROAD's myon aktos-t at 2000/7 Hz. No datasheet here: its white-noise densities are read off
# trial 01 at rest (per-sample std 0.04-0.07 m/s^2 and 0.0016-0.0022 rad/s, divided by
# sqrt(285.7 Hz)); they only set the static-detection thresholds (DESIGN.md 5.1).
BROAD_CFG = Config(
    imu=ImuConfig(rate_hz=2000.0 / 7.0, accelerometer_noise_density=3.5e-3, gyroscope_noise_density=1.0e-4),
    align=AlignConfig(min_static_s=5.0),
)


def load(name: str) -> dict[str, np.ndarray]:
    path = BROAD / f"{name}.csv"
    if not path.exists():
        pytest.skip(f"real data {path} absent")
    data = np.genfromtxt(path, delimiter=",", names=True)
    return {k: data[k] for k in data.dtype.names}


def coarse_error_deg(name: str) -> tuple[float, np.ndarray]:
    d = load(name)
    imu = ImuStream(d["t_s"], np.column_stack([d["gyr_x"], d["gyr_y"], d["gyr_z"]]),
                    np.column_stack([d["acc_x"], d["acc_y"], d["acc_z"]]))
    w = find_static_window(imu, BROAD_CFG)
    sel = (d["t_s"] >= w.t_start_s) & (d["t_s"] <= w.t_end_s)
    f = imu.acc_m_s2[sel].mean(axis=0)
    m = np.column_stack([d["mag_x"], d["mag_y"], d["mag_z"]])[sel].mean(axis=0)
    R_est = coarse_alignment(f, m, inclination_rad=None, declination_rad=0.0)
    q = np.column_stack([d["opt_qw"], d["opt_qx"], d["opt_qy"], d["opt_qz"]])[sel]
    q = q[np.isfinite(q).all(axis=1)]
    q *= np.sign(q[:, :1] + 1e-12)  # one hemisphere before averaging
    q_ref = q.mean(axis=0)
    R_ref = quat_to_rot(q_ref / np.linalg.norm(q_ref))
    err = np.degrees(np.linalg.norm(so3_log(R_ref.T @ R_est)))
    rpy_err = np.degrees(rots_to_rpy(np.array([R_est]))[0] - rots_to_rpy(np.array([R_ref]))[0])
    return float(err), rpy_err


@pytest.mark.data
@pytest.mark.parametrize("name", UNDISTURBED)
def test_coarse_alignment_within_two_degrees_on_undisturbed_trials(name):
    err, rpy = coarse_error_deg(name)
    assert err <= 2.0, (err, rpy)


@pytest.mark.data
@pytest.mark.parametrize("name", DISTURBED)
def test_disturbed_trials_show_the_magnetic_error(name):
    """Not a bound: a magnet near the IMU bends the heading; the test pins that the error is
    reported (finite) and that roll and pitch, from gravity alone, stay within 2 degrees."""
    err, rpy = coarse_error_deg(name)
    assert np.isfinite(err)
    assert abs(rpy[0]) <= 2.0 and abs(rpy[1]) <= 2.0
