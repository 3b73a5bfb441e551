"""``uavpose export-reference``: the folder from a ULog written by the test helper; refusals; the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from io_ulog_writer import px4_topics, reference_topics, write_ulog
from uavpose.app.export_reference import export_reference
from uavpose.cli import main
from uavpose.errors import InputError
from uavpose.io import read_trajectory
from uavpose.io.output_folder import MARKER
from uavpose.io.px4_reference import read_px4_reference


@pytest.fixture
def ulog(tmp_path):
    path = tmp_path / "log.ulg"
    write_ulog(path, reference_topics(), params={"EKF2_MAG_DECL": -3.5, "EKF2_DECL_TYPE": 7.0})
    return path


def test_folder_round_trip(ulog, tmp_path):
    s = export_reference(ulog, tmp_path / "ref")
    out = tmp_path / "ref"
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "attitude.tum", "pose.tum", "gps.tum", "reference.json"])
    ref = read_px4_reference(ulog)
    att = read_trajectory(out / "attitude.tum")
    np.testing.assert_array_equal(att.t_ns(), ref.attitude.t_ns())  # the log's clock, exactly
    np.testing.assert_allclose(att.q_wxyz, ref.attitude.q_wxyz, atol=1e-12)
    np.testing.assert_allclose(read_trajectory(out / "gps.tum").p, ref.gps.p, atol=1e-12)
    assert len(read_trajectory(out / "pose.tum")) == 7
    js = json.loads((out / "reference.json").read_text())
    assert js == json.loads(json.dumps(s))
    assert js["files"]["attitude.tum"]["poses"] == 50 and js["files"]["attitude.tum"]["rate_hz"] == pytest.approx(20.0)
    y = js["yaw_reference"]
    assert y["north"] == "true" and y["px4_EKF2_MAG_DECL_deg"] == -3.5 and y["wmm_model"] == "WMM-2020"
    assert -20.0 < y["wmm_declination_deg"] < 20.0 and js["reports"]["gps"]["no_3d_fix"] == 1


def test_not_written_are_named(tmp_path):
    write_ulog(tmp_path / "att.ulg", {"vehicle_attitude": reference_topics()["vehicle_attitude"]})
    s = export_reference(tmp_path / "att.ulg", tmp_path / "ref")
    assert list(s["files"]) == ["attitude.tum"]
    assert s["not_written"] == ["vehicle_local_position", "vehicle_gps_position / sensor_gps"]


def test_existing_folder_kept_without_overwrite(ulog, tmp_path):
    export_reference(ulog, tmp_path / "ref")
    with pytest.raises(InputError, match="exists already"):
        export_reference(ulog, tmp_path / "ref")
    export_reference(ulog, tmp_path / "ref", overwrite=True)


def test_cli_refuses_log_without_estimate_in_one_line(tmp_path, capsys):
    topics, _, _ = px4_topics()
    write_ulog(tmp_path / "imu.ulg", topics)
    rc = main(["export-reference", str(tmp_path / "imu.ulg"), "--out", str(tmp_path / "ref")])
    err = capsys.readouterr().err.strip()
    assert rc == 1 and "\n" not in err and "imu.ulg: missing topic(s) vehicle_attitude" in err
    assert not (tmp_path / "ref").exists()


def test_cli_prints_what_was_written(ulog, tmp_path, capsys):
    assert main(["export-reference", str(ulog), "--out", str(tmp_path / "ref")]) == 0
    out = capsys.readouterr().out
    assert "attitude.tum: 50 poses at 20.0 Hz from vehicle_attitude" in out and "EKF2_MAG_DECL -3.50 deg" in out
