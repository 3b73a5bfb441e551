"""Declination: --declination, the WMM at a ULog's first GPS fix, the calibration, none; the run's yaw says which."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from io_ulog_writer import reference_topics, rest_imu, write_ulog
from uavpose.app.declination import resolve_declination, wmm_declination_deg, yaw_reference
from uavpose.app.run import run_recording
from uavpose.errors import InputError
from uavpose.io.px4_reference import GpsFix
from uavpose.io.ulog import read_ulog


def test_wmm_value_of_pygeomag_documentation():
    # pygeomag's own example: the Space Needle, WMM-2025 at 2025.25 -> 15.0656 deg; 2025-04-02 is 2025.249
    utc = 1743552000.0  # 2025-04-02T00:00:00Z
    d_deg, model = wmm_declination_deg(GpsFix(47.6205, -122.3493, 0.0, 0, utc))
    assert model == "WMM-2025" and d_deg == pytest.approx(15.0656, abs=0.01)


def test_fix_without_date_refused():
    with pytest.raises(InputError, match="no date"):
        wmm_declination_deg(GpsFix(47.0, 8.0, 0.0, 0, None))


@pytest.fixture
def ulog_gps(tmp_path):
    path = tmp_path / "gps.ulg"
    write_ulog(path, {**rest_imu(), **reference_topics()}, params={"EKF2_MAG_DECL": -3.5})
    return path


class TestResolve:
    def test_flag_wins(self, ulog_gps):
        d = resolve_declination(read_ulog(ulog_gps), ulog_gps, -1.25)
        assert (d.declination_deg, d.north, d.source) == (-1.25, "true", "--declination")

    def test_flag_out_of_range(self, ulog_gps):
        with pytest.raises(InputError, match="--declination"):
            resolve_declination(read_ulog(ulog_gps), ulog_gps, float("nan"))

    def test_ulog_gps_gives_wmm(self, ulog_gps):
        d = resolve_declination(read_ulog(ulog_gps), ulog_gps, None)
        expected, _ = wmm_declination_deg(GpsFix(47.0, 8.0, 400.0, 0, 1_618_986_658.2))
        assert d.north == "true" and d.declination_deg == pytest.approx(expected) and "WMM-2020" in d.source

    def test_no_gps_is_magnetic_with_px4_hint(self, tmp_path):
        write_ulog(tmp_path / "nogps.ulg", rest_imu(), params={"EKF2_MAG_DECL": -3.5})
        d = resolve_declination(read_ulog(tmp_path / "nogps.ulg"), tmp_path / "nogps.ulg", None)
        assert (d.declination_deg, d.north) == (0.0, "magnetic") and "--declination -3.50" in d.hint

    def test_calibration_value_used(self, tmp_path):
        write_ulog(tmp_path / "nogps.ulg", rest_imu())
        ds = read_ulog(tmp_path / "nogps.ulg")
        ds = dataclasses.replace(ds, calib=dataclasses.replace(ds.calib, mag_declination_rad=math.radians(2.0)))
        d = resolve_declination(ds, tmp_path / "nogps.ulg", None)
        assert d.declination_deg == pytest.approx(2.0) and d.north == "true" and "calibration" in d.source

    def test_no_magnetometer_heading_is_none(self):
        from uavpose.app.declination import Declination

        assert yaw_reference(Declination(0.0, "magnetic", "none given"), used_magnetometer=False)["north"] == "none"


def test_run_applies_the_wmm_declination_to_the_yaw(ulog_gps, tmp_path):
    s = run_recording(ulog_gps, tmp_path / "run")
    y = s["yaw_reference"]
    assert y["north"] == "true" and json.loads((tmp_path / "run" / "summary.json").read_text())["yaw_reference"] == y
    # the field points along the body's x (FRD): the body faces magnetic north, true heading D, ENU yaw 90 - D
    assert s["alignment"]["yaw_deg"] == pytest.approx(90.0 - y["declination_deg"], abs=0.2)
    assert np.isfinite(y["declination_deg"]) and abs(y["declination_deg"]) > 1.0
