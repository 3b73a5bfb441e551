"""A minimal ULog writer for tests (format: docs.px4.io "ULog File Format"), version 1.

Writes: the 16-byte header, a flag-bits message 'B', one format 'F' per topic, one add-logged 'A'
per topic, then data 'D' messages in time order. Fields are (type, name) with types from
uint64_t/float/double/uint8_t/int8_t/uint16_t and arrays as ``float[3]``.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

_FMT = {"uint64_t": "Q", "float": "f", "double": "d", "uint8_t": "B", "int8_t": "b", "uint16_t": "H",
        "int16_t": "h", "uint32_t": "I", "int32_t": "i"}


def _msg(kind: str, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def write_ulog(path: Path, topics: dict[str, tuple[list[tuple[str, str]], list[tuple]]], t_start_us: int = 0,
               params: dict[str, float] | None = None) -> None:
    """``topics``: name -> (fields [(type, name)], rows [tuple of values, first is the timestamp]);
    ``params``: float parameters (PX4's initial parameters, 'P' messages)."""
    out = bytearray(b"ULog\x01\x12\x35" + bytes([1]) + struct.pack("<Q", t_start_us))
    out += _msg("B", bytes(8) + bytes(8) + bytes(24))
    for name, (fields, _) in topics.items():
        out += _msg("F", (name + ":" + "".join(f"{t} {n};" for t, n in fields)).encode())
    for key, value in (params or {}).items():
        k = f"float {key}".encode()
        out += _msg("P", struct.pack("<B", len(k)) + k + struct.pack("<f", value))
    events = []
    for msg_id, (name, (fields, rows)) in enumerate(topics.items()):
        out += _msg("A", struct.pack("<BH", 0, msg_id) + name.encode())
        fmt = "<" + "".join(_pack_code(t) for t, _ in fields)
        for row in rows:
            flat = []
            for v in row:
                flat.extend(np.atleast_1d(v).tolist())
            events.append((int(row[0]), msg_id, struct.pack(fmt, *flat)))
    for _, msg_id, payload in sorted(events, key=lambda e: (e[0], e[1])):
        out += _msg("D", struct.pack("<H", msg_id) + payload)
    Path(path).write_bytes(bytes(out))


def _pack_code(t: str) -> str:
    if "[" in t:
        base, n = t[:-1].split("[")
        return _FMT[base] * int(n)
    return _FMT[t]


# ------------------------------------------------------------------ a PX4 recording to write

T0_US = 1_000_000
SC_FIELDS = [("uint64_t", "timestamp"), ("float[3]", "gyro_rad"), ("uint32_t", "accelerometer_timestamp_relative"),
             ("float[3]", "accelerometer_m_s2")]


def px4_topics(n=400, bad_row=None):
    """PX4 topics of a seeded flight at rest for :func:`write_ulog`: (topics, gyro, acc); ``bad_row``
    gets a NaN gyro value."""
    rng = np.random.default_rng(0)
    gyro = rng.normal(0, 0.1, (n, 3)).astype(np.float32)
    acc = (np.array([0.0, 0.0, -9.81]) + rng.normal(0, 0.1, (n, 3))).astype(np.float32)
    if bad_row is not None:
        gyro[bad_row, 1] = np.nan
    sc = (SC_FIELDS, [(T0_US + 5000 * i, gyro[i], 0, acc[i]) for i in range(n)])
    mag = ([("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[3]", "magnetometer_ga")],
           [(T0_US + 20000 * i + 10, T0_US + 20000 * i, np.array([0.2, 0.05, 0.4])) for i in range(n // 4)])
    dist = ([("uint64_t", "timestamp"), ("float", "min_distance"), ("float", "max_distance"), ("float", "current_distance"),
             ("int8_t", "signal_quality"), ("uint8_t", "orientation")],
            [(T0_US + 50000 * i, 0.2, 6.0, 1.0 + 0.125 * i, 0 if i == 3 else 100, 25) for i in range(n // 10)])
    q = np.array([np.cos(0.25), 0.0, 0.0, np.sin(0.25)])  # 0.5 rad yaw about NED's down axis
    vo = ([("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[3]", "position"), ("float[4]", "q")],
          [(T0_US + 40000 * i + 30000, T0_US + 40000 * i, np.array([0.5 * i, 0.0, -1.0]), q) for i in range(n // 8)])
    return {"sensor_combined": sc, "vehicle_magnetometer": mag, "distance_sensor": dist, "vehicle_visual_odometry": vo}, gyro, acc


# ------------------------------------------------------------------ PX4's estimate and GPS, an IMU at rest

YAW, PITCH, ROLL = np.radians([30.0, 10.0, -20.0])  # PX4's heading (from north, clockwise), nose up, right wing down
LAT, LON, ALT = 47.0, 8.0, 400.0


def _q_ned_frd() -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_euler("ZYX", [YAW, PITCH, ROLL]).as_quat()
    return np.array([w, x, y, z])


def reference_topics(n_att: int = 50, n_pos: int = 10, fix_types=(2, 3, 3, 3)) -> dict:
    """vehicle_attitude (20 Hz, one attitude), local position (3 rows not valid), GPS (first row 2-D)."""
    q = _q_ned_frd()
    att = ([("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[4]", "q")],
           [(T0_US + 50_000 * i + 100, T0_US + 50_000 * i, q) for i in range(n_att)])
    pos = ([("uint64_t", "timestamp"), ("float", "x"), ("float", "y"), ("float", "z"), ("uint8_t", "xy_valid"),
            ("uint8_t", "z_valid")],
           [(T0_US + 100_000 * i + 20_000, 1.0 + i, 2.0, 3.0, 0 if i < 3 else 1, 1) for i in range(n_pos)])
    offsets = [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1e-4, 0.0, 0.0), (0.0, 1e-4, 10.0)]  # lat, lon [deg], alt [m]
    gps = ([("uint64_t", "timestamp"), ("uint64_t", "time_utc_usec"), ("int32_t", "lat"), ("int32_t", "lon"),
            ("int32_t", "alt"), ("uint8_t", "fix_type")],
           [(T0_US + 200_000 * (i + 1), 1_618_986_658_000_000 + 200_000 * i, round((LAT + d[0]) * 1e7),
             round((LON + d[1]) * 1e7), round((ALT + d[2]) * 1e3), f) for i, (d, f) in enumerate(zip(offsets, fix_types))])
    return {"vehicle_attitude": att, "vehicle_local_position": pos, "vehicle_gps_position": gps}


def rest_imu(n=800):
    """sensor_combined (200 Hz, level, quiet) and vehicle_magnetometer (50 Hz, field along FRD x, down)."""
    rng = np.random.default_rng(0)
    gyro = rng.normal(0, 1e-3, (n, 3)).astype(np.float32)
    acc = (np.array([0.0, 0.0, -9.81]) + rng.normal(0, 0.01, (n, 3))).astype(np.float32)
    sc = (SC_FIELDS, [(T0_US + 5000 * i, gyro[i], 0, acc[i]) for i in range(n)])
    mag = ([("uint64_t", "timestamp"), ("float[3]", "magnetometer_ga")],
           [(T0_US + 20000 * i, np.array([0.2, 0.0, 0.4])) for i in range(n // 4)])
    return {"sensor_combined": sc, "vehicle_magnetometer": mag}
