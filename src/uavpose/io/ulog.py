"""PX4 ULog -> :class:`Dataset`, through ``pyulog``.

Topics (PX4 message definitions; stamps in us since boot, ``timestamp_sample`` when the topic has
it, else ``timestamp``), each stream from the first of its topics the log has (or the one
``topics={role: name}`` picks, ``uavpose run --topic NAME=ROLE``; ``skip_topics`` leaves topics out):

* imu: ``sensor_combined`` (``gyro_rad[3]`` [rad/s], ``accelerometer_m_s2[3]`` [m/s^2] at
  ``timestamp``; ``accelerometer_timestamp_relative`` is ignored: one sample), else ``vehicle_imu``
  (``delta_angle[3]`` [rad] / ``delta_angle_dt`` [us], ``delta_velocity[3]`` [m/s] /
  ``delta_velocity_dt`` [us]), else ``sensor_gyro`` + ``sensor_accel`` (``x, y, z``; the
  accelerometer interpolated linearly to the gyro's stamps, which are the samples);
* mag: ``vehicle_magnetometer`` (``magnetometer_ga[3]``), else ``sensor_mag`` (``x, y, z``), else the
  magnetometer inside ``sensor_combined`` of older logs (``magnetometer_ga[3]`` at ``timestamp +
  magnetometer_timestamp_relative``, each sample once though it is logged at the IMU rate):
  gauss -> uT (x 100);
* range: ``distance_sensor``: ``current_distance`` [m], ``min_distance``/``max_distance`` ->
  calibration; ``signal_quality == 0`` (PX4: invalid) -> NaN. With several instances the
  downward-facing one (``orientation == 25``) is used; none or several downward -> :class:`InputError`;
* vo: ``vehicle_visual_odometry``: ``position[3]`` (or ``x, y, z``) and ``q[4]`` (w, x, y, z).

PX4's FRD body and NED world become the project's FLU and ENU through :mod:`uavpose.io.px4_frames`
(the one place): body vectors ``(x, -y, -z)``, the VO attitude ``q_VB_FLU = q_VB_FRD ⊗ [0, 1, 0, 0]``,
the downward range sensor ``R_BR = diag(1, -1, -1)``. The VO of a ULog is the vehicle pose, so the
returned calibration has ``T_BC = I`` unless ``calib`` is given. Rows follow the
:mod:`uavpose.io.table` policy. An optional stream's topic (mag, range, vo) that is unusable by it,
or fails its checks, is skipped with one warning naming it and why (``meta["topics_skipped"]``); the
run goes on with the rest. :func:`ulog_streams` does the mapping on pyulog-like ``data_list`` objects
(``name``, ``multi_id``, ``data`` dict of arrays) so it can be tested alone.
"""

from __future__ import annotations

import contextlib
import io
import logging
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..dataset import Calibration, Dataset, check_range_limits
from ..errors import InputError
from .assemble import NsStreams, build_dataset, read_optional
from .checks import check_acc, check_gyro, check_mag, unit_quaternion_rows
from .px4_frames import T_BR_DOWNWARD, body_frd_flu, body_frd_to_flu
from .table import ReadReport, Table, finish

log = logging.getLogger(__name__)

GAUSS_TO_UT = 100.0  # 1 G = 100 uT
ROTATION_DOWNWARD_FACING = 25  # PX4 distance_sensor orientation of a downward sensor
RELATIVE_TIMESTAMP_INVALID = 2147483647  # PX4: no sample behind a *_timestamp_relative
IMU_TOPICS = ("sensor_combined", "vehicle_imu", "sensor_gyro")  # sensor_gyro: with sensor_accel
MAG_TOPICS = ("vehicle_magnetometer", "sensor_mag", "sensor_combined")
ROLE_TOPICS = {"imu": IMU_TOPICS, "mag": MAG_TOPICS, "range": ("distance_sensor",), "vo": ("vehicle_visual_odometry",)}
TOPICS = ("sensor_combined", "vehicle_imu", "sensor_gyro", "sensor_accel", "vehicle_magnetometer", "sensor_mag",
          "distance_sensor", "vehicle_visual_odometry")


def _vec(d: dict, names: Sequence[str], source: str) -> np.ndarray:
    missing = [n for n in names if n not in d]
    if missing:
        raise InputError(f"{source}: missing field(s) {', '.join(missing)}")
    return np.column_stack([np.asarray(d[n], dtype=float) for n in names])


def _any_vec(d: dict, options: Sequence[Sequence[str]], source: str) -> np.ndarray:
    for names in options:
        if all(n in d for n in names):
            return _vec(d, names, source)
    return _vec(d, options[0], source)


def _stamps_ns(d: dict, source: str) -> np.ndarray:
    key = "timestamp_sample" if "timestamp_sample" in d else "timestamp"
    if key not in d:
        raise InputError(f"{source}: no timestamp field")
    return np.asarray(d[key], dtype=np.int64) * 1000


def _table(source: str, t_ns: np.ndarray, values: np.ndarray, nan_ok: tuple[int, ...] = ()) -> Table:
    """Rows through the read policy: non-finite (outside ``nan_ok``) -> malformed, then order."""
    rep = ReadReport(rows=len(t_ns), row_word="sample")
    bad_cols = [j for j in range(values.shape[1]) if j not in nan_ok]
    bad = ~np.isfinite(values[:, bad_cols]).all(axis=1) if bad_cols else np.zeros(len(t_ns), bool)
    tab = Table(Path(source), [], [], [], t_ns, values, np.arange(1, len(t_ns) + 1), rep)
    return finish(tab.drop(bad, "non-finite value"), source.split(" topic ")[-1])


def _by_name(data_list: Sequence[Any]) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for d in data_list:
        out.setdefault(d.name, []).append(d)
    return out


def _single(items: list[Any], name: str, source: str) -> Any:
    if len(items) > 1:
        ids = ", ".join(str(d.multi_id) for d in items)
        log.warning("%s: %d instances of %s (%s); using multi_id %s", source, len(items), name, ids, items[0].multi_id)
    return sorted(items, key=lambda d: d.multi_id)[0]


def choose_topics(present: set[str], topics: dict[str, str] | None, skip: tuple[str, ...], source: str,
                  sc_has_mag: bool) -> dict[str, str | None]:
    """Role -> topic (None: absent) from the topics the log has, the user's picks and skips."""
    topics = dict(topics or {})
    bad = sorted(set(topics) - set(ROLE_TOPICS))
    if bad:
        raise InputError(f"{source}: --topic ...={bad[0]}: a ULog has no {bad[0]} stream (roles: {', '.join(ROLE_TOPICS)})")
    unknown = sorted(set(skip) - present)
    if unknown:
        raise InputError(f"{source}: --skip-topic {', '.join(unknown)}: not in the log")
    chosen: dict[str, str | None] = {}
    for role, names in ROLE_TOPICS.items():
        if role in topics:
            name = {"sensor_accel": "sensor_gyro"}.get(topics[role], topics[role]) if role == "imu" else topics[role]
            if name not in names:
                raise InputError(f"{source}: --topic {topics[role]}={role}: not a {role} topic (one of {', '.join(names)})")
            if name not in present:
                raise InputError(f"{source}: --topic {topics[role]}={role}: no {name} topic in the log")
            chosen[role] = name
            continue
        ok = [n for n in names if n in present and n not in skip and (n != "sensor_combined" or role == "imu" or sc_has_mag)
              and (n != "sensor_gyro" or "sensor_accel" in present and "sensor_accel" not in skip)]
        chosen[role] = ok[0] if ok else None
    if chosen["imu"] is None:
        raise InputError(f"{source}: no sensor_combined topic (the IMU stream is required; nor vehicle_imu, "
                         "nor sensor_gyro with sensor_accel)")
    return chosen


def ulog_streams(data_list: Sequence[Any], source: str = "ulog", topics: dict[str, str] | None = None,
                 skip_topics: tuple[str, ...] = ()) -> tuple[NsStreams, dict[str, Any]]:
    """Map pyulog ``data_list`` to :class:`NsStreams`; also return calibration fields found, and under
    ``"_skipped"`` the optional topics left out as unusable (topic -> why)."""
    by_name = _by_name(data_list)
    sc = by_name.get("sensor_combined")
    sc_has_mag = bool(sc) and "magnetometer_ga[0]" in sc[0].data
    chosen = choose_topics(set(by_name), topics, tuple(skip_topics), source, sc_has_mag)
    s = NsStreams()
    calib: dict[str, Any] = {}
    _read_imu(s, by_name, chosen["imu"], source)
    skipped: dict[str, str] = {}

    def read_range() -> None:
        s.range, found = _distance(by_name["distance_sensor"], source, s.reports)
        calib.update(found)

    for role, read in (("mag", lambda: _read_mag(s, by_name, chosen["mag"], source)), ("range", read_range),
                       ("vo", lambda: _read_vo(s, by_name, source))):
        if chosen[role] is not None and not read_optional(source, chosen[role], role, read, skipped):
            setattr(s, role, None)
    if skipped:
        calib["_skipped"] = skipped
    return s, calib


def _read_imu(s: NsStreams, by_name: dict, name: str, source: str) -> None:
    src = f"{source} topic {name}"
    d = _single(by_name[name], name, source).data
    if name == "sensor_combined":
        gyro = _vec(d, [f"gyro_rad[{i}]" for i in range(3)], src)
        acc = _vec(d, [f"accelerometer_m_s2[{i}]" for i in range(3)], src)
        t = _stamps_ns(d, src)
    elif name == "vehicle_imu":
        dt_a, dt_v = (_vec(d, [k], src)[:, 0] * 1e-6 for k in ("delta_angle_dt", "delta_velocity_dt"))
        with np.errstate(divide="ignore", invalid="ignore"):  # dt 0: NaN, counted malformed
            gyro = _vec(d, [f"delta_angle[{i}]" for i in range(3)], src) / np.where(dt_a > 0, dt_a, np.nan)[:, None]
            acc = _vec(d, [f"delta_velocity[{i}]" for i in range(3)], src) / np.where(dt_v > 0, dt_v, np.nan)[:, None]
        t = _stamps_ns(d, src)
    else:  # sensor_gyro's samples, sensor_accel interpolated to them (NaN outside its span: malformed)
        src = f"{source} topic sensor_gyro+sensor_accel"
        da = _single(by_name["sensor_accel"], "sensor_accel", source).data
        gyro, t = _vec(d, ["x", "y", "z"], src), _stamps_ns(d, src)
        acc_raw, ta = _vec(da, ["x", "y", "z"], src), _stamps_ns(da, src)
        order = np.argsort(ta, kind="stable")
        acc = np.column_stack([np.interp(t, ta[order], acc_raw[order, j], left=np.nan, right=np.nan) for j in range(3)])
    tab = _table(src, t, np.hstack([body_frd_flu(gyro), body_frd_flu(acc)]))
    check_gyro(tab.values[:, 0:3], [], src)
    check_acc(tab.values[:, 3:6], [], src)
    s.imu = {"t_ns": tab.t_ns, "gyro_rad_s": tab.values[:, 0:3], "acc_m_s2": tab.values[:, 3:6]}
    s.reports[name] = tab.report.as_dict()


def _read_mag(s: NsStreams, by_name: dict, name: str, source: str) -> None:
    src = f"{source} topic {name}"
    d = _single(by_name[name], name, source).data
    field = _any_vec(d, [[f"magnetometer_ga[{i}]" for i in range(3)], ["x", "y", "z"]], src)
    t = _stamps_ns(d, src)
    if name == "sensor_combined":  # logged at the IMU rate: each magnetometer sample once, at its own stamp
        rel = _vec(d, ["magnetometer_timestamp_relative"], src)[:, 0]
        ok = rel != RELATIVE_TIMESTAMP_INVALID
        t = t + np.where(ok, rel, 0).astype(np.int64) * 1000
        new = ok & np.r_[True, (np.diff(t) != 0) | (np.diff(field, axis=0) != 0).any(axis=1)]
        t, field = t[new], field[new]
    tab = _table(src, t, body_frd_flu(field) * GAUSS_TO_UT)
    check_mag(tab.values, src)
    s.mag = {"t_ns": tab.t_ns, "field_B": tab.values}
    s.reports[name if name != "sensor_combined" else "sensor_combined.magnetometer"] = tab.report.as_dict()


def _read_vo(s: NsStreams, by_name: dict, source: str) -> None:
    src = f"{source} topic vehicle_visual_odometry"
    d = _single(by_name["vehicle_visual_odometry"], "vehicle_visual_odometry", source).data
    p = _any_vec(d, [[f"position[{i}]" for i in range(3)], ["x", "y", "z"]], src)
    q = _vec(d, [f"q[{i}]" for i in range(4)], src)
    t = _stamps_ns(d, src)
    ok = ~unit_quaternion_rows(np.where(np.isfinite(q), q, 0.0)) & np.isfinite(p).all(axis=1)
    tab = _table(src, t, np.where(ok[:, None], np.hstack([p, q]), np.nan))
    s.vo = {"t_ns": tab.t_ns, "p_VC": tab.values[:, 0:3], "q_VC": body_frd_to_flu(tab.values[:, 3:7])}
    s.reports["vehicle_visual_odometry"] = tab.report.as_dict()


def _distance(items: list[Any], source: str, reports: dict) -> tuple[dict, dict]:
    if len(items) > 1:
        down = [d for d in items if "orientation" in d.data and len(d.data["orientation"])
                and int(np.median(d.data["orientation"])) == ROTATION_DOWNWARD_FACING]
        if len(down) != 1:
            ids = ", ".join(str(d.multi_id) for d in items)
            raise InputError(f"{source}: {len(items)} distance_sensor instances ({ids}) and "
                             f"{len(down)} facing down; cannot choose")
        items = down
    item = items[0]
    src = f"{source} topic distance_sensor"
    d = item.data
    r = _vec(d, ["current_distance"], src)[:, 0]
    if "signal_quality" in d:
        r = np.where(np.asarray(d["signal_quality"]) == 0, np.nan, r)
    tab = _table(src, _stamps_ns(d, src), r[:, None], nan_ok=(0,))
    reports["distance_sensor"] = tab.report.as_dict()
    calib: dict[str, Any] = {}
    for key, name in (("range_min_m", "min_distance"), ("range_max_m", "max_distance")):
        if name in d and len(d[name]) and np.isfinite(np.median(d[name])):
            calib[key] = float(np.median(d[name]))
    check_range_limits(calib.get("range_min_m", Calibration.range_min_m), calib.get("range_max_m", Calibration.range_max_m),
                       f"{src}: min_distance, max_distance")
    orient = d.get("orientation")
    if orient is None or (len(orient) and int(np.median(orient)) == ROTATION_DOWNWARD_FACING):
        calib["T_BR"] = T_BR_DOWNWARD.copy()
    return {"t_ns": tab.t_ns, "range_m": tab.values[:, 0]}, calib


def open_ulog(path: str | Path, topics) -> Any:
    """pyulog's ``ULog`` of the file at ``path`` with ``topics`` only; what pyulog prints is logged
    as one warning; a file it cannot read is the project's one-line error."""
    from pyulog import ULog

    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such ULog file")
    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):  # pyulog prints its warnings
            ulog = ULog(str(path), list(topics))
    except Exception as e:  # noqa: BLE001 - pyulog raises many kinds on a corrupt file
        raise InputError(f"{path}: not a readable ULog ({type(e).__name__}: {' '.join(str(e).split())[:160]})") from e
    if said.getvalue().strip():
        log.warning("%s: pyulog: %s", path, " | ".join(said.getvalue().split("\n"))[:300])
    return ulog


def read_ulog(path: str | Path, calib: Calibration | None = None, topics: dict[str, str] | None = None,
              skip_topics: tuple[str, ...] = ()) -> Dataset:
    """Read a PX4 ULog file into a :class:`Dataset` (module docstring for the mapping)."""
    path = Path(path)
    ulog = open_ulog(path, TOPICS)
    s, found = ulog_streams(ulog.data_list, str(path), topics, skip_topics)
    skipped = found.pop("_skipped", None)
    if calib is None:
        calib = Calibration(T_BC=np.eye(4), **found)
    parsed, total = ulog_extent(path)
    meta = {"source": str(path), "format": "ulog", "simulated": False,
            "file_corrupt": bool(ulog.file_corruption) or parsed < total}
    if skipped:
        meta["topics_skipped"] = skipped
    if parsed < total:
        meta["file_truncated"] = {"reason": "the last message is cut", "bytes_read": parsed, "bytes_total": total}
    ds = build_dataset(s, calib, path.stem, meta, source=str(path))
    if meta["file_corrupt"]:
        span = float(ds.imu.t_s[-1] - ds.imu.t_s[0]) if len(ds.imu) else 0.0
        what = "corrupt ULog (pyulog found corrupt data)" if ulog.file_corruption else "truncated ULog"
        log.warning("%s: %s: %d of %d bytes parsed; only what parsed is used, %d IMU samples over %.1f s, "
                    "%d VO poses", path, what, parsed, total, len(ds.imu), span, len(ds.vo) if ds.vo is not None else 0)
    return ds


def ulog_extent(path: Path) -> tuple[int, int]:
    """(bytes up to the end of the last complete message, file size) of a ULog.

    A ULog is a 16-byte header and messages of ``uint16 size, uint8 type, size bytes``; a file that
    does not end on a message boundary was cut (a cut on a boundary cannot be told from a log that
    ended there). pyulog drops the incomplete message without a word, hence this walk.
    """
    data = path.read_bytes()
    pos, n = 16, len(data)
    while pos + 3 <= n:
        end = pos + 3 + int.from_bytes(data[pos:pos + 2], "little")
        if end > n:
            break
        pos = end
    return min(pos, n), n
