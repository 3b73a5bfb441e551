"""The sensor report before a run: each stream, its count, rate, span and role; the warnings it
implies (position unaided, a VO without a metric scale, a stream largely unfused), each quiet
when the data are fine."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from uavpose.app.sensor_report import (UNUSED_FRACTION, format_sensor_report, sensor_report, sensor_warnings,
                                       unused_warnings)
from uavpose.cli import main
from uavpose.config import Config
from uavpose.io import write_asl
from uavpose.sim.scenarios import simulate


@pytest.fixture(scope="module")
def ds():
    return simulate("short-flight", 0)


def test_each_stream_is_listed_with_its_count_rate_span_and_role(ds):
    rows = {r["stream"]: r for r in sensor_report(ds, Config(), {"input": "rec"})}
    assert set(rows) == {"imu", "mag", "range", "vo", "truth"}
    assert rows["imu"]["samples"] == len(ds.imu) and rows["imu"]["rate_hz"] == pytest.approx(200.0)
    assert rows["vo"]["rate_hz"] == pytest.approx(25.0) and rows["vo"]["fused"]
    assert rows["range"]["span_s"][0] == pytest.approx(ds.range.t_s[0] - ds.imu.t_s[0])
    assert not rows["truth"]["fused"] and rows["truth"]["source"] == "rec"
    text = format_sensor_report(list(rows.values()))
    assert text.splitlines()[0] == "sensors:" and len(text.splitlines()) == 6


def test_the_warnings_of_missing_aiding_and_quiet_when_there_is_some(ds):
    assert sensor_warnings(ds) == []
    no_range = dataclasses.replace(ds, range=None)
    assert sensor_warnings(no_range)[0].startswith("VO without a metric scale source")
    row = {r["stream"]: r for r in sensor_report(no_range, Config(), {})}["vo"]
    assert not row["fused"] and "no metric scale source" in row["role"]
    assert sensor_warnings(dataclasses.replace(ds, range=None, vo=None))[0].startswith("position unaided")


def test_a_stream_largely_unfused_is_named_and_a_mostly_fused_one_is_not():
    def streams(used, gated):
        return {"range": {"read": 110, "used": used, "gated": gated, "unused": 10 + 100 - used - gated, "late": 0,
                          "dropped": 0, "before_filter": 10}}

    n_ok = int(100 * (1 - UNUSED_FRACTION))
    assert unused_warnings(streams(n_ok, 100 - n_ok), Config()) == []
    w = unused_warnings(streams(n_ok - 1, 100 - n_ok + 1), Config())
    assert len(w) == 1 and w[0].startswith(f"range: {100 - n_ok + 1} of its 100 samples after the filter's start")
    assert unused_warnings(streams(0, 0), Config()) == []  # never fused: fusion_warnings says so
    vo = {"vo": {"read": 110, "used": 60, "gated": 2, "unused": 48, "late": 0, "dropped": 0, "before_filter": 10}}
    assert len(unused_warnings(vo, Config())) == 1
    assert unused_warnings(vo, Config(), {"vo": 38}) == []  # 38 poses waited for the take-off scale: 2 of 62 lost
    mag = {"mag": {"read": 100, "used": 1, "gated": 0, "unused": 99, "late": 0, "dropped": 0, "before_filter": 0}}
    assert unused_warnings(mag, Config()) == []  # the magnetometer at alignment only
    heading = dataclasses.replace(Config(), vision=dataclasses.replace(Config().vision, use_mag_heading=True))
    assert len(unused_warnings(mag, heading)) == 1


@pytest.mark.slow
def test_run_prints_the_report_before_the_filter_and_keeps_it(ds, tmp_path, capsys):
    rec = tmp_path / "rec"
    write_asl(dataclasses.replace(ds, range=None), rec)
    assert main(["run", str(rec), "--out", str(tmp_path / "out")]) == 0
    cap = capsys.readouterr()
    assert cap.out.index("sensors:") < cap.out.index("aligned on")
    assert "uavpose: warning: VO without a metric scale source" in cap.err
    s = json.loads((tmp_path / "out/summary.json").read_text())
    assert [r["stream"] for r in s["sensors"]] == ["imu", "mag", "vo", "truth"]
    assert np.isclose(s["sensors"][0]["rate_hz"], 200.0)


def test_the_stillness_line_says_on_or_off_and_why(ds):
    from uavpose.app.sensor_report import stillness_line
    from uavpose.config import StillConfig

    assert "off (still.mode auto: the position is aided" in stillness_line(ds, Config())
    unaided = dataclasses.replace(ds, vo=None, range=None)
    assert "zero velocity and zero rate wherever the IMU is still (still.mode auto" in stillness_line(unaided, Config())
    assert "(still.mode is on)" in stillness_line(ds, Config(still=StillConfig(mode="on")))
    text = format_sensor_report(sensor_report(ds, Config(), {"input": "rec"}), stillness_line(ds, Config()))
    assert text.splitlines()[-1].startswith("  zupt   stillness updates: off")


def test_a_skipped_topic_is_listed_with_its_reason_and_none_when_none_was(ds):
    assert not any(r["span_s"] is None for r in sensor_report(ds, Config(), {"input": "rec"}))
    bad = dataclasses.replace(ds, meta={**ds.meta, "topics_skipped": {"/odom": "vo: 150 of 150 rows unusable"}})
    rows = sensor_report(bad, Config(), {"input": "rec"})
    assert rows[-1]["source"] == "/odom" and not rows[-1]["fused"]
    assert format_sensor_report(rows).splitlines()[-1] == "  vo     topic /odom: skipped by the reader: 150 of 150 rows unusable"
