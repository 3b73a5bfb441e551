"""``uavpose run`` on the real V1_01 IMU with the synthetic monocular VO of tests/app/test_run.py
(ORB-SLAM2 stereo / 5) and every VO stamp 30 ms early: the camera-IMU time offset t_d is
estimated (docs/design.md 3.9), and said in summary.json, time_offset.csv and the report."""

from __future__ import annotations

import json

import pytest

from uavpose.app.run import run_recording
from uavpose.eval.run_files import TIME_OFFSET_COLUMNS, read_csv_columns
from uavpose.io import read_trajectory
from uavpose.io.trajectory import Trajectory, write_tum
from test_run import VO_FACTOR, euroc, needs_data  # noqa: F401  (euroc: the fixture)

SHIFT_S = -0.030  # every VO stamp 30 ms before the instant it shows: t_d = +30 ms


@needs_data
@pytest.mark.slow
def test_euroc_v101_vo_stamps_shifted_30_ms_give_t_d(euroc, tmp_path):
    """Measured (docs/design.md 3.9): unshifted t_d +0.5 +- 1.0 ms (ORB-SLAM2's stamps are the
    images'), ATE 0.061 m; stamps -30 ms: t_d +29.2 +- 1.1 ms, ATE 0.051 m; +30 ms: -28.5 ms."""
    peer = read_trajectory(euroc["vo"])
    vo = tmp_path / "vo_shifted.tum"
    write_tum(Trajectory(peer.t_s + SHIFT_S, peer.p, peer.q_wxyz, peer.t0_ns), vo)
    s = run_recording(euroc["aug"], tmp_path / "run", vo=vo, config_path=euroc["config"])
    td = s["time_offset"]
    assert td["estimated"] and td["updates"] > 1000
    assert abs(td["estimate_s"] + SHIFT_S) < 0.005 and td["sigma_s"] < 0.003, td
    assert s["metrics"]["ate_se3_rmse_m"] <= 0.10, s["metrics"]["ate_se3_rmse_m"]  # the bound of the unshifted run
    assert abs(s["scale"]["estimate"] / VO_FACTOR - 1.0) <= 0.03, s["scale"]
    cols = read_csv_columns(tmp_path / "run" / "time_offset.csv", TIME_OFFSET_COLUMNS)
    assert len(cols["t"]) == td["updates"] and cols["estimate"][-1] == pytest.approx(td["estimate_s"], abs=1e-9)
    assert cols["sigma"][0] > 5 * cols["sigma"][-1]  # learnt in flight
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["time_offset"]["updates"] == td["updates"]
    assert 'id="time_offset"' in (tmp_path / "run" / "report.html").read_text()
