"""PX4's own estimate and its GPS from a ULog, in the project's frames (docs/design.md 9.1).

Topics (PX4 message definitions; stamps ``timestamp_sample`` when the topic has it, else
``timestamp``, us since boot, as :mod:`uavpose.io.ulog`, so they share the run's clock):

* ``vehicle_attitude``: ``q[4]`` Hamilton (w, x, y, z), FRD body to NED;
* ``vehicle_local_position``: ``x, y, z`` [m], NED about PX4's own origin; rows PX4 flags as not
  valid (``xy_valid`` or ``z_valid`` 0) are left out and counted;
* ``vehicle_gps_position`` or ``sensor_gps``: ``lat, lon`` [1e-7 deg] and ``alt`` [mm] (or, in
  newer logs, ``latitude_deg, longitude_deg, altitude_msl_m``), ``fix_type`` (rows below a 3-D
  fix, 3, are left out and counted), ``time_utc_usec`` (0 when the receiver had no time).

Frames (:mod:`uavpose.io.px4_frames`): W is ENU, B is FLU (docs/design.md 2), so ``q_WB = Q_ENU_NED ⊗ q_NED_FRD ⊗ Q_FRD_FLU`` and
``p_W = (y, x, -z)``. GPS positions go from WGS-84 geodetic to ECEF to ENU about the first 3-D fix.
Rows follow the :mod:`uavpose.io.table` policy (non-finite or non-unit -> malformed, then order).
:func:`px4_reference` does the mapping on pyulog-like ``data_list`` objects so it can be tested alone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..errors import InputError
from ..geometry import quat_wxyz_to_xyzw, quat_xyzw_to_wxyz
from .checks import unit_quaternion_rows
from .px4_frames import attitude_ned_frd_enu_flu, world_ned_enu
from .table import ReadReport, Table, finish
from .trajectory import Trajectory
from .ulog import open_ulog

ATTITUDE = "vehicle_attitude"
LOCAL_POSITION = "vehicle_local_position"
GPS_TOPICS = ("vehicle_gps_position", "sensor_gps")
TOPICS = (ATTITUDE, LOCAL_POSITION, *GPS_TOPICS)
PARAMS = ("EKF2_MAG_DECL", "EKF2_DECL_TYPE")
FIX_3D = 3  # PX4 fix_type of a 3-D fix
WGS84_A_M = 6378137.0
WGS84_E2 = 6.69437999014e-3
FRAME_CONVERSION = ("q_WB = Q_ENU_NED * q_NED_FRD * Q_FRD_FLU (W: ENU, B: FLU; Hamilton, w x y z); "
                    "p_W = (y, x, -z) of PX4's NED; GPS: WGS-84 -> ECEF -> ENU about the first 3-D fix")


@dataclass(frozen=True)
class GpsFix:
    """One GPS fix: WGS-84 ``lat_deg``, ``lon_deg``, altitude ``alt_m`` (AMSL), ``t_ns`` since boot,
    ``utc_s`` (Unix seconds; None when the receiver gave no time)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    t_ns: int
    utc_s: float | None


@dataclass(frozen=True)
class Px4Reference:
    """PX4's estimate in W/B (``attitude``: positions 0; ``pose``: local positions with the attitude
    interpolated at their stamps), GPS in ENU about ``first_fix`` (attitude identity), the PX4
    parameters of :data:`PARAMS` found, and per-topic counts (``reports``). Absent parts are None."""

    attitude: Trajectory
    pose: Trajectory | None
    gps: Trajectory | None
    first_fix: GpsFix | None
    params: dict = field(default_factory=dict)
    reports: dict = field(default_factory=dict)


def _stamps_ns(d: dict, source: str) -> np.ndarray:
    key = "timestamp_sample" if "timestamp_sample" in d else "timestamp"
    if key not in d:
        raise InputError(f"{source}: no timestamp field")
    return np.asarray(d[key], dtype=np.int64) * 1000


def _columns(d: dict, names: Sequence[str], source: str) -> np.ndarray:
    missing = [n for n in names if n not in d]
    if missing:
        raise InputError(f"{source}: missing field(s) {', '.join(missing)}")
    return np.column_stack([np.asarray(d[n], dtype=float) for n in names])


def _rows(source: str, t_ns: np.ndarray, values: np.ndarray, bad: np.ndarray) -> Table:
    """Rows through the read policy: ``bad`` | non-finite -> malformed, then duplicates and order."""
    rep = ReadReport(rows=len(t_ns), row_word="message")
    tab = Table(Path(source), [], [], [], t_ns, values, np.arange(1, len(t_ns) + 1), rep)
    bad = bad | ~np.isfinite(values).all(axis=1)
    return finish(tab.drop(bad, "non-finite or non-unit value"), source.split(" topic ")[-1])


def _trajectory(t_ns: np.ndarray, p: np.ndarray, q_wxyz: np.ndarray) -> Trajectory:
    t0 = int(t_ns[0])
    return Trajectory((t_ns - t0) * 1e-9, p, q_wxyz, t0)


def geodetic_to_enu(lat_deg: np.ndarray, lon_deg: np.ndarray, alt_m: np.ndarray, origin: GpsFix) -> np.ndarray:
    """ENU [m] about ``origin`` of WGS-84 positions (through ECEF; exact, no flat-earth step)."""

    def ecef(lat, lon, h):
        la, lo = np.radians(lat), np.radians(lon)
        n = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * np.sin(la) ** 2)
        return np.column_stack([(n + h) * np.cos(la) * np.cos(lo), (n + h) * np.cos(la) * np.sin(lo),
                                (n * (1.0 - WGS84_E2) + h) * np.sin(la)])

    d = ecef(np.asarray(lat_deg), np.asarray(lon_deg), np.asarray(alt_m)) - ecef(
        np.array([origin.lat_deg]), np.array([origin.lon_deg]), np.array([origin.alt_m]))
    la, lo = np.radians(origin.lat_deg), np.radians(origin.lon_deg)
    R_enu_ecef = np.array([[-np.sin(lo), np.cos(lo), 0.0],
                           [-np.sin(la) * np.cos(lo), -np.sin(la) * np.sin(lo), np.cos(la)],
                           [np.cos(la) * np.cos(lo), np.cos(la) * np.sin(lo), np.sin(la)]])
    return d @ R_enu_ecef.T


def _first(topics: dict, name: str) -> Any:
    return sorted(topics[name], key=lambda d: d.multi_id)[0]


def _attitude(item: Any, source: str, reports: dict) -> Trajectory:
    src = f"{source} topic {ATTITUDE}"
    q = _columns(item.data, [f"q[{i}]" for i in range(4)], src)
    bad = unit_quaternion_rows(np.where(np.isfinite(q), q, 0.0))
    tab = _rows(src, _stamps_ns(item.data, src), q, bad)
    reports[ATTITUDE] = {**tab.report.as_dict(), "multi_id": int(item.multi_id)}
    return _trajectory(tab.t_ns, np.zeros((len(tab.t_ns), 3)), attitude_ned_frd_enu_flu(tab.values))


def _pose(item: Any, attitude: Trajectory, source: str, reports: dict) -> Trajectory | None:
    """Local positions (valid rows inside the attitude's span) with the attitude slerped at their stamps."""
    src = f"{source} topic {LOCAL_POSITION}"
    d = item.data
    p = _columns(d, ["x", "y", "z"], src)
    valid = np.ones(len(p), dtype=bool)
    for flag in ("xy_valid", "z_valid"):
        if flag in d:
            valid &= np.asarray(d[flag]) != 0
    t_att = attitude.t_ns()
    t_all = _stamps_ns(d, src)
    inside = (t_all >= t_att[0]) & (t_all <= t_att[-1])
    rep = {"rows": len(p), "not_valid": int((~valid).sum()), "outside_attitude_span": int((valid & ~inside).sum())}
    keep = valid & inside
    if not keep.any():
        reports[LOCAL_POSITION] = {**rep, "used": 0, "multi_id": int(item.multi_id)}
        return None
    tab = _rows(src, t_all[keep], world_ned_enu(p[keep]), np.zeros(int(keep.sum()), dtype=bool))
    reports[LOCAL_POSITION] = {**rep, **{k: v for k, v in tab.report.as_dict().items() if k != "rows"},
                               "multi_id": int(item.multi_id)}
    t_s = (tab.t_ns - attitude.t0_ns) * 1e-9
    if len(attitude) == 1:
        q = np.broadcast_to(attitude.q_wxyz[0], (len(t_s), 4))
    else:
        slerp = Slerp(attitude.t_s, Rotation.from_quat(quat_wxyz_to_xyzw(attitude.q_wxyz)))
        q = quat_xyzw_to_wxyz(slerp(np.clip(t_s, attitude.t_s[0], attitude.t_s[-1])).as_quat())
    return _trajectory(tab.t_ns, tab.values, q * np.where(q[:, :1] < 0, -1.0, 1.0))


def _gps_columns(d: dict, src: str) -> np.ndarray:
    """(N, 3) latitude [deg], longitude [deg], altitude AMSL [m] of either GPS message layout."""
    if all(k in d for k in ("latitude_deg", "longitude_deg", "altitude_msl_m")):
        return _columns(d, ["latitude_deg", "longitude_deg", "altitude_msl_m"], src)
    return _columns(d, ["lat", "lon", "alt"], src) * np.array([1e-7, 1e-7, 1e-3])


def _gps(item: Any, name: str, source: str, reports: dict) -> tuple[Trajectory | None, GpsFix | None]:
    src = f"{source} topic {name}"
    d = item.data
    lla = _gps_columns(d, src)
    fix = np.asarray(d["fix_type"]) >= FIX_3D if "fix_type" in d else np.ones(len(lla), dtype=bool)
    rep = {"topic": name, "rows": len(lla), "no_3d_fix": int((~fix).sum()), "multi_id": int(item.multi_id)}
    if not fix.any():
        reports["gps"] = {**rep, "used": 0}
        return None, None
    utc = np.asarray(d.get("time_utc_usec", np.zeros(len(lla))), dtype=float)[fix]
    tab = _rows(src, _stamps_ns(d, src)[fix], np.column_stack([lla[fix], utc]), np.zeros(int(fix.sum()), dtype=bool))
    reports["gps"] = {**rep, **{k: v for k, v in tab.report.as_dict().items() if k != "rows"}}
    v = tab.values
    first = GpsFix(float(v[0, 0]), float(v[0, 1]), float(v[0, 2]), int(tab.t_ns[0]),
                   float(v[0, 3]) * 1e-6 if v[0, 3] > 0 else None)
    p = geodetic_to_enu(v[:, 0], v[:, 1], v[:, 2], first)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(p), 1))
    return _trajectory(tab.t_ns, p, q), first


def px4_reference(data_list: Sequence[Any], params: dict | None = None, source: str = "ulog") -> Px4Reference:
    """PX4's estimate and GPS from pyulog-like ``data_list`` (``name``, ``multi_id``, ``data``).

    Raises :class:`InputError` naming ``source`` when ``vehicle_attitude`` is absent (the one topic
    every comparison needs); the other topics are optional and reported absent.
    """
    topics: dict[str, list[Any]] = {}
    for d in data_list:
        topics.setdefault(d.name, []).append(d)
    if ATTITUDE not in topics:
        absent = [t for t in (ATTITUDE, LOCAL_POSITION) if t not in topics]
        if not any(g in topics for g in GPS_TOPICS):
            absent.append(" or ".join(GPS_TOPICS))
        raise InputError(f"{source}: missing topic(s) {', '.join(absent)}: no PX4 attitude estimate "
                         f"({ATTITUDE} is required) to export")
    reports: dict = {}
    attitude = _attitude(_first(topics, ATTITUDE), source, reports)
    pose = _pose(_first(topics, LOCAL_POSITION), attitude, source, reports) if LOCAL_POSITION in topics else None
    gps, fix = None, None
    gps_name = next((g for g in GPS_TOPICS if g in topics), None)
    if gps_name is not None:
        gps, fix = _gps(_first(topics, gps_name), gps_name, source, reports)
    found = {k: float(v) for k, v in (params or {}).items() if k in PARAMS}
    return Px4Reference(attitude, pose, gps, fix, found, reports)


def read_px4_reference(path: str | Path) -> Px4Reference:
    """:func:`px4_reference` of the ULog file at ``path`` (through pyulog)."""
    ulog = open_ulog(path, TOPICS)
    return px4_reference(ulog.data_list, ulog.initial_parameters, str(path))


def read_gps_site(path: str | Path) -> tuple[GpsFix | None, dict]:
    """The first 3-D GPS fix of a ULog (None without a GPS topic or a 3-D fix) and the PX4
    parameters of :data:`PARAMS` it holds."""
    ulog = open_ulog(path, GPS_TOPICS)
    params = {k: float(v) for k, v in ulog.initial_parameters.items() if k in PARAMS}
    for name in GPS_TOPICS:
        items = [d for d in ulog.data_list if d.name == name]
        if items:
            return _gps(sorted(items, key=lambda d: d.multi_id)[0], name, str(path), {})[1], params
    return None, params


__all__ = ["FRAME_CONVERSION", "GpsFix", "Px4Reference", "geodetic_to_enu",
           "px4_reference", "read_gps_site", "read_px4_reference"]
