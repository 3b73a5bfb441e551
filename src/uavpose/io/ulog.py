"""PX4 ULog -> :class:`Dataset`, through ``pyulog``.

Topics (PX4 message definitions; stamps in us since boot, ``timestamp_sample`` when the topic has
it, else ``timestamp``):

* ``sensor_combined``: ``gyro_rad[3]`` [rad/s], ``accelerometer_m_s2[3]`` [m/s^2] at ``timestamp``
  (``accelerometer_timestamp_relative`` is ignored: gyro and accelerometer are taken as one sample);
* ``vehicle_magnetometer`` (``magnetometer_ga[3]``) or, without it, ``sensor_mag`` (``x, y, z``):
  gauss -> uT (x 100);
* ``distance_sensor``: ``current_distance`` [m], ``min_distance``/``max_distance`` -> calibration;
  ``signal_quality == 0`` (PX4: invalid) -> NaN. With several instances the downward-facing one
  (``orientation == 25``) is used; none or several downward -> :class:`InputError`;
* ``vehicle_visual_odometry``: ``position[3]`` (or ``x, y, z``) and ``q[4]`` (w, x, y, z) -> vo.

PX4's body frame is FRD; B here is FLU (docs/design.md section 2: z up for a level vehicle), so gyro,
accelerometer and magnetometer become ``(x, -y, -z)``, the VO attitude ``q_VB_FLU = q_VB_FRD ⊗
[0, 1, 0, 0]``, the downward range sensor ``R_BR = diag(1, -1, -1)`` (+z down). The VO of a ULog is
the vehicle pose, so the returned calibration has ``T_BC = I`` unless ``calib`` is given. Rows
follow the :mod:`uavpose.io.table` policy. :func:`ulog_streams` does the mapping on pyulog-like
``data_list`` objects (``name``, ``multi_id``, ``data`` dict of arrays) so it can be tested alone.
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
from ..geometry import quats_mul
from .assemble import NsStreams, build_dataset
from .checks import check_acc, check_gyro, check_mag, unit_quaternion_rows
from .table import ReadReport, Table, finish

log = logging.getLogger(__name__)

GAUSS_TO_UT = 100.0  # 1 G = 100 uT
ROTATION_DOWNWARD_FACING = 25  # PX4 distance_sensor orientation of a downward sensor
_FRD_TO_FLU = np.array([1.0, -1.0, -1.0])
_Q_FRD_FLU = np.array([0.0, 1.0, 0.0, 0.0])  # 180 deg about x: FLU axes expressed in FRD
TOPICS = ("sensor_combined", "vehicle_magnetometer", "sensor_mag", "distance_sensor", "vehicle_visual_odometry")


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


def ulog_streams(data_list: Sequence[Any], source: str = "ulog") -> tuple[NsStreams, dict[str, Any]]:
    """Map pyulog ``data_list`` to :class:`NsStreams`; also return calibration fields found."""
    topics = _by_name(data_list)
    s = NsStreams()
    calib: dict[str, Any] = {}
    if "sensor_combined" not in topics:
        raise InputError(f"{source}: no sensor_combined topic (the IMU stream is required)")
    src = f"{source} topic sensor_combined"
    d = _single(topics["sensor_combined"], "sensor_combined", source).data
    gyro = _vec(d, [f"gyro_rad[{i}]" for i in range(3)], src) * _FRD_TO_FLU
    acc = _vec(d, [f"accelerometer_m_s2[{i}]" for i in range(3)], src) * _FRD_TO_FLU
    tab = _table(src, _stamps_ns(d, src), np.hstack([gyro, acc]))
    check_gyro(tab.values[:, 0:3], [], src)
    check_acc(tab.values[:, 3:6], [], src)
    s.imu = {"t_ns": tab.t_ns, "gyro_rad_s": tab.values[:, 0:3], "acc_m_s2": tab.values[:, 3:6]}
    s.reports["sensor_combined"] = tab.report.as_dict()
    mag_name = "vehicle_magnetometer" if "vehicle_magnetometer" in topics else ("sensor_mag" if "sensor_mag" in topics else None)
    if mag_name:
        src = f"{source} topic {mag_name}"
        d = _single(topics[mag_name], mag_name, source).data
        field = _any_vec(d, [[f"magnetometer_ga[{i}]" for i in range(3)], ["x", "y", "z"]], src)
        tab = _table(src, _stamps_ns(d, src), field * GAUSS_TO_UT * _FRD_TO_FLU)
        check_mag(tab.values, src)
        s.mag = {"t_ns": tab.t_ns, "field_B": tab.values}
        s.reports[mag_name] = tab.report.as_dict()
    if "distance_sensor" in topics:
        s.range, calib = _distance(topics["distance_sensor"], source, s.reports)
    if "vehicle_visual_odometry" in topics:
        src = f"{source} topic vehicle_visual_odometry"
        d = _single(topics["vehicle_visual_odometry"], "vehicle_visual_odometry", source).data
        p = _any_vec(d, [[f"position[{i}]" for i in range(3)], ["x", "y", "z"]], src)
        q = _vec(d, [f"q[{i}]" for i in range(4)], src)
        t = _stamps_ns(d, src)
        ok = ~unit_quaternion_rows(np.where(np.isfinite(q), q, 0.0)) & np.isfinite(p).all(axis=1)
        tab = _table(src, t, np.where(ok[:, None], np.hstack([p, q]), np.nan))
        q_flu = quats_mul(tab.values[:, 3:7], _Q_FRD_FLU)
        s.vo = {"t_ns": tab.t_ns, "p_VC": tab.values[:, 0:3], "q_VC": q_flu}
        s.reports["vehicle_visual_odometry"] = tab.report.as_dict()
    return s, calib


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
        calib["T_BR"] = np.diag([1.0, -1.0, -1.0, 1.0])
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


def read_ulog(path: str | Path, calib: Calibration | None = None) -> Dataset:
    """Read a PX4 ULog file into a :class:`Dataset` (module docstring for the mapping)."""
    path = Path(path)
    ulog = open_ulog(path, TOPICS)
    s, found = ulog_streams(ulog.data_list, str(path))
    if calib is None:
        calib = Calibration(T_BC=np.eye(4), **found)
    parsed, total = ulog_extent(path)
    meta = {"source": str(path), "format": "ulog", "simulated": False,
            "file_corrupt": bool(ulog.file_corruption) or parsed < total}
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
