"""Issue 16's comparison with the flight controller on the real PX4 logs of ../shared/data/px4_ulog:
``uavpose run`` (declination applied: the WMM at the GPS fix, or PX4's EKF2_MAG_DECL where the log
has no GPS), ``export-reference`` and ``eval --attitude-only`` against PX4's vehicle_attitude."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from uavpose.cli import main

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "px4_ulog"
LOGS = ("ecl_log008", "pyulog_sample_log_small")
pytestmark = [pytest.mark.data, pytest.mark.slow,
              pytest.mark.skipif(not DATA.is_dir(), reason=f"real data absent: {DATA}")]


@pytest.fixture(scope="module")
def compared(request, tmp_path_factory) -> tuple[dict, dict]:
    """(the eval row against PX4's attitude, the run's yaw_reference) of one log."""
    log = DATA / f"{request.param}.ulg"
    tmp = tmp_path_factory.mktemp(request.param)
    assert main(["export-reference", str(log), "--out", str(tmp / "ref")]) == 0
    ref = json.loads((tmp / "ref" / "reference.json").read_text())
    run = ["run", str(log), "--out", str(tmp / "run")]
    if "first_gps_fix" not in ref["yaw_reference"]:  # no GPS: PX4's own declination
        run += ["--declination", str(ref["yaw_reference"]["px4_EKF2_MAG_DECL_deg"])]
    assert main(run) == 0
    assert main(["eval", "--attitude-only", str(tmp / "run" / "trajectory.tum"), "--gt", str(tmp / "ref" / "attitude.tum"),
                 "--json", str(tmp / "att.json")]) == 0
    row = json.loads((tmp / "att.json").read_text())["rows"][0]
    return row, json.loads((tmp / "run" / "summary.json").read_text())["yaw_reference"]


@pytest.mark.parametrize("compared", LOGS, indirect=True)
def test_roll_and_pitch_within_half_a_degree(compared):
    row, yaw_ref = compared
    assert yaw_ref["north"] == "true" and row["n_matched"] > 500
    assert row["roll_deg"]["rmse"] <= 0.5 and row["pitch_deg"]["rmse"] <= 0.5


@pytest.mark.parametrize("compared", [
    "ecl_log008",  # measured 1.12 deg: the magnetometer's yaw fused in flight (no VO), yaw-only
    pytest.param("pyulog_sample_log_small", marks=pytest.mark.xfail(
        strict=True, reason="PX4's reference yaw drifts 12 deg in 6.5 s while the vehicle is still (its EKF2's z gyro "
                            "bias off by ~0.06 rad/s); its magnetometer reads a 45 uT horizontal field where the WMM "
                            "has 14 uT (docs/design.md 9.1)")),
], indirect=True)
def test_yaw_within_two_degrees_with_declination(compared):
    row, _ = compared
    assert row["yaw_deg"]["rmse"] <= 2.0


def test_pyulog_sample_px4_yaw_moves_while_the_vehicle_is_still():
    """The evidence behind the xfail above (docs/design.md 9.1): over the sample's IMU span the raw
    gyro is still about z, PX4's bias-corrected rate is not, and its yaw moves; ours holds."""
    import numpy as np
    from pyulog import ULog

    from uavpose.geometry import quat_to_rot, rots_to_rpy
    from uavpose.io.ulog import read_ulog
    from uavpose.pipeline import run_pipeline

    log = DATA / "pyulog_sample_log_small.ulg"
    u = ULog(str(log), ["sensor_combined", "vehicle_angular_velocity", "vehicle_attitude"])
    data = {d.name: d.data for d in u.data_list}
    assert abs(np.mean(data["sensor_combined"]["gyro_rad[2]"])) < 0.005  # still about z
    assert np.mean(data["vehicle_angular_velocity"]["xyz[2]"]) < -0.04  # PX4: turning at > 2 deg/s
    q = np.column_stack([data["vehicle_attitude"][f"q[{i}]"] for i in range(4)])
    yaw = np.degrees(np.unwrap(np.arctan2(2 * (q[:, 0] * q[:, 3] + q[:, 1] * q[:, 2]), 1 - 2 * (q[:, 2]**2 + q[:, 3]**2))))
    assert yaw.max() - yaw.min() > 8.0
    res = run_pipeline(read_ulog(log))
    ours = np.degrees(np.unwrap(rots_to_rpy(np.array([quat_to_rot(x) for x in res.q_WB[::20]]))[:, 2]))
    assert ours.max() - ours.min() < 1.0
