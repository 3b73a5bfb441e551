"""PX4 ULog variants: the IMU from vehicle_imu or sensor_gyro + sensor_accel, the magnetometer inside
sensor_combined (older logs), topics picked and skipped by name, an unusable optional topic skipped."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from io_ulog_writer import SC_FIELDS, T0_US, px4_topics, write_ulog
from uavpose.errors import InputError
from uavpose.io.ulog import RELATIVE_TIMESTAMP_INVALID, read_ulog

N = 400
RNG = np.random.default_rng(4)
GYRO = RNG.normal(0, 0.1, (N, 3)).astype(np.float32)
ACC = (np.array([0.0, 0.0, -9.81]) + RNG.normal(0, 0.1, (N, 3))).astype(np.float32)


def vehicle_imu(dt_us=4000):
    fields = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[3]", "delta_angle"),
              ("float[3]", "delta_velocity"), ("uint16_t", "delta_angle_dt"), ("uint16_t", "delta_velocity_dt")]
    rows = [(T0_US + dt_us * i + 100, T0_US + dt_us * i, GYRO[i] * dt_us * 1e-6, ACC[i] * dt_us * 1e-6, dt_us, dt_us)
            for i in range(N)]
    return fields, rows


def sensor_xyz(values, period_us, offset_us=0):
    fields = [("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float", "x"), ("float", "y"), ("float", "z")]
    return fields, [(T0_US + period_us * i + offset_us + 50, T0_US + period_us * i + offset_us, *values[i]) for i in range(len(values))]


def skipped(caplog) -> list[str]:
    return [r.getMessage() for r in caplog.records if "skipped, the run goes on" in r.getMessage()]


def test_imu_from_vehicle_imu(tmp_path):
    write_ulog(tmp_path / "a.ulg", {"vehicle_imu": vehicle_imu()})
    ds = read_ulog(tmp_path / "a.ulg")
    assert len(ds.imu) == N and ds.meta["read_report"]["vehicle_imu"]["used"] == N
    np.testing.assert_allclose(ds.imu.gyro_rad_s, GYRO * [1, -1, -1], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(ds.imu.acc_m_s2, ACC * [1, -1, -1], rtol=1e-5)
    assert np.median(np.diff(ds.imu.t_s)) == pytest.approx(0.004)


def test_imu_from_sensor_gyro_and_sensor_accel(tmp_path):
    acc = ACC[: N // 2]  # the accelerometer at half the rate, its stamps between the gyro's
    write_ulog(tmp_path / "a.ulg", {"sensor_gyro": sensor_xyz(GYRO, 5000), "sensor_accel": sensor_xyz(acc, 10000, 2500)})
    ds = read_ulog(tmp_path / "a.ulg")
    t_g, t_a = 5000.0 * np.arange(N), 10000.0 * np.arange(N // 2) + 2500.0
    inside = (t_g >= t_a[0]) & (t_g <= t_a[-1])  # the gyro samples outside the accelerometer's span: malformed
    assert len(ds.imu) == inside.sum() and ds.meta["read_report"]["sensor_gyro"]["malformed"] == N - inside.sum()
    np.testing.assert_allclose(ds.imu.gyro_rad_s, GYRO[inside] * [1, -1, -1], rtol=1e-6)
    want = np.column_stack([np.interp(t_g[inside], t_a, acc[:, j].astype(float)) for j in range(3)]) * [1, -1, -1]
    np.testing.assert_allclose(ds.imu.acc_m_s2, want, rtol=1e-6)


def sc_with_mag(n=N, every=4):
    fields = SC_FIELDS + [("float[3]", "magnetometer_ga"), ("int32_t", "magnetometer_timestamp_relative")]
    rows = []
    for i in range(n):
        k = i // every  # the magnetometer's sample k, logged with every IMU sample until the next one
        rel = (T0_US + 20000 * k) - (T0_US + 5000 * i)
        field = np.array([0.2, 0.05 * (k % 3), 0.4], np.float32)
        rows.append((T0_US + 5000 * i, GYRO[i], 0, ACC[i], field, rel if i > 0 else RELATIVE_TIMESTAMP_INVALID))
    return fields, rows


def test_magnetometer_inside_sensor_combined(tmp_path, caplog):
    write_ulog(tmp_path / "a.ulg", {"sensor_combined": sc_with_mag()})
    with caplog.at_level(logging.WARNING):
        ds = read_ulog(tmp_path / "a.ulg")
    assert len(ds.mag) == N // 4 - 1  # once each; the first row's stamp is invalid
    np.testing.assert_allclose(np.diff(ds.mag.t_s), 0.02)
    np.testing.assert_allclose(ds.mag.field_B[0], [20.0, -5.0, -40.0], rtol=1e-6)
    assert skipped(caplog) == [] and not any("duplicate" in r.getMessage() for r in caplog.records)


def test_topic_picked_and_skipped(tmp_path):
    topics, _, _ = px4_topics()
    topics["sensor_combined"] = sc_with_mag()
    topics["vehicle_imu"] = vehicle_imu(5000)
    write_ulog(tmp_path / "a.ulg", topics)
    assert "sensor_combined" in read_ulog(tmp_path / "a.ulg").meta["read_report"]  # the default order
    ds = read_ulog(tmp_path / "a.ulg", topics={"imu": "vehicle_imu"})
    assert "vehicle_imu" in ds.meta["read_report"] and "vehicle_magnetometer" in ds.meta["read_report"]
    ds = read_ulog(tmp_path / "a.ulg", skip_topics=("vehicle_magnetometer",))
    assert "sensor_combined.magnetometer" in ds.meta["read_report"]
    ds = read_ulog(tmp_path / "a.ulg", skip_topics=("vehicle_magnetometer", "distance_sensor", "vehicle_visual_odometry"),
                   topics={"mag": "sensor_combined"})
    assert ds.range is None and ds.vo is None and len(ds.mag) == N // 4 - 1
    for kw, match in (({"topics": {"truth": "vehicle_local_position"}}, "a ULog has no truth stream"),
                      ({"topics": {"mag": "distance_sensor"}}, "not a mag topic"),
                      ({"topics": {"imu": "sensor_gyro"}}, "no sensor_gyro topic in the log"),
                      ({"skip_topics": ("nope",)}, "--skip-topic nope: not in the log")):
        with pytest.raises(InputError, match=match):
            read_ulog(tmp_path / "a.ulg", **kw)


def test_unusable_optional_topic_skipped_with_one_warning(tmp_path, caplog):
    topics, _, _ = px4_topics()
    fields, rows = topics["vehicle_visual_odometry"]
    topics["vehicle_visual_odometry"] = (fields, [r[:3] + (np.zeros(4),) for r in rows])  # zero quaternions
    write_ulog(tmp_path / "a.ulg", topics)
    with caplog.at_level(logging.WARNING):
        ds = read_ulog(tmp_path / "a.ulg")
    assert len(skipped(caplog)) == 1 and "vehicle_visual_odometry" in skipped(caplog)[0]
    assert ds.vo is None and ds.mag is not None and ds.range is not None
    assert "vehicle_visual_odometry" in ds.meta["topics_skipped"]
    good, _, _ = px4_topics()
    write_ulog(tmp_path / "b.ulg", good)
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        ds = read_ulog(tmp_path / "b.ulg")
    assert skipped(caplog) == [] and ds.vo is not None and "topics_skipped" not in ds.meta
