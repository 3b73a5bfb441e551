"""ASL / EuRoC folders (``DIR/mav0/<sensor>/data.csv`` + ``sensor.yaml``) <-> :class:`Dataset`.

Streams read (docs/design.md section 9): ``imu0`` (required; EuRoC columns ``#timestamp [ns],
w_RS_S_x [rad s^-1], ..., a_RS_S_z [m s^-2]``), ``cam0`` (``sensor.yaml`` -> ``calib.T_BC``,
``calib.camera``; ``data.csv`` ``#timestamp [ns],filename`` -> image paths), ground truth
``state_groundtruth_estimate0/data.csv`` (p, q(w,x,y,z), v, b_w, b_a), and this project's
``mag0`` (``#timestamp [ns],m_x [uT],m_y [uT],m_z [uT]``, unit converted from the header),
``range0`` (``#timestamp [ns],range [m]``; NaN/inf = no echo; ``sensor.yaml`` with ``T_BS``
whose +z is the beam, ``min_range``, ``max_range``) and ``vo0`` (``#timestamp [ns],p_x,p_y,p_z,
q_w,q_x,q_y,q_z[,segment][,latency [ns]]``: camera pose in V, VO units).

Extrinsics are made relative to the IMU: ``T_BC = inv(T_BS_imu0) T_BS_cam0`` (B is the IMU frame,
docs/design.md section 2). Bad rows follow :mod:`uavpose.io.table`, units :mod:`uavpose.io.checks`;
an IMU step longer than ``imu_max_gap_s`` is an error, longer than 4 periods is counted in the
report's ``gaps`` and warned about.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from ..config import ImuConfig
from ..dataset import Calibration, Dataset, check_range_limits
from ..errors import InputError
from ..geometry import pose_inv
from .asl_write import write_mav0
from .output_folder import output_folder
from .assemble import NsStreams, build_dataset
from .asl_yaml import imu_noise, load_yaml, matrix4, number, read_camera_yaml
from .checks import check_acc, check_gyro, check_mag, count_gaps, mag_factor_to_ut, unit_quaternion_rows
from .table import ReadReport, Table, finish, parse_ns, read_table
from .trajectory import read_trajectory

log = logging.getLogger(__name__)

IMU_MAX_GAP_S = 1.0  # an IMU step longer than this makes the file unusable [s]
GAP_PERIODS = 4.0  # a step longer than this many nominal periods is counted as a gap [-]


def mav0_folder(path: str | Path) -> Path:
    """``DIR/mav0`` for ``DIR`` or ``DIR/mav0``."""
    path = Path(path)
    if (path / "mav0").is_dir():
        return path / "mav0"
    if path.is_dir() and (path.name == "mav0" or (path / "imu0").is_dir()):
        return path
    raise InputError(f"{path}: not an ASL folder (no mav0/ or imu0/ inside)")


def read_asl(path: str | Path, images: bool = True, camchain: str | Path | None = None,
             imu_yaml: str | Path | None = None, require_imu: bool = True,
             imu_max_gap_s: float = IMU_MAX_GAP_S) -> Dataset:
    """Read an ASL folder into a :class:`Dataset`.

    ``camchain``/``imu_yaml``: Kalibr files used instead of ``cam0``/``imu0`` ``sensor.yaml``.
    ``images=False`` skips the image list. ``require_imu=False`` accepts a folder without
    ``imu0/data.csv`` (an empty IMU stream; e.g. a camera-only excerpt).
    """
    mav0 = mav0_folder(path)
    s = NsStreams()
    sim: list[str] = []
    T_B_imu, noise = _imu_calibration(mav0, imu_yaml, sim)
    T_imu_B = pose_inv(T_B_imu)
    s.imu = _imu_stream(mav0, imu_max_gap_s, require_imu, s.reports)
    calib_kw: dict = {"imu_noise": noise, **_camera_calibration(mav0, camchain, T_imu_B, sim)}
    if images and (mav0 / "cam0" / "data.csv").is_file():
        s.images = _read_images(mav0 / "cam0", s.reports)
    calib_kw.update(_read_other_streams(mav0, s, T_imu_B, sim))
    body = _yaml_if(mav0 / "body.yaml")
    name = str(body.get("name") or mav0.parent.name or "dataset")
    meta = {"source": str(mav0), "format": "asl", "simulated": bool(sim), "simulated_streams": sorted(sim)}
    firsts = s.first_stamps()
    t0 = body.get("t0_ns")  # the writer's epoch, kept when it is not after the first stamp
    t0 = int(t0) if isinstance(t0, int) and (not firsts or t0 <= min(firsts)) else None
    return build_dataset(s, Calibration(**calib_kw), name, meta, t0_ns=t0, source=str(mav0))


def _imu_calibration(mav0: Path, imu_yaml: str | Path | None, sim: list[str]) -> tuple[np.ndarray, ImuConfig | None]:
    """``T_BS`` of imu0 and its noise (a Kalibr ``imu_yaml`` overrides ``sensor.yaml``'s)."""
    T_B_imu = np.eye(4)
    noise = None
    if (mav0 / "imu0" / "sensor.yaml").is_file():
        d = load_yaml(mav0 / "imu0" / "sensor.yaml")
        T_B_imu = matrix4(d.get("T_BS", np.eye(4).tolist()), f"{mav0 / 'imu0' / 'sensor.yaml'}: T_BS")
        if "gyroscope_noise_density" in d:
            noise = imu_noise(d, str(mav0 / "imu0" / "sensor.yaml"))
        _mark(d, "imu", sim)
    if imu_yaml is not None:
        from .kalibr import read_kalibr_imu

        noise = read_kalibr_imu(imu_yaml)
    return T_B_imu, noise


def _imu_stream(mav0: Path, max_gap_s: float, required: bool, reports: dict) -> dict:
    if (mav0 / "imu0" / "data.csv").is_file():
        return _read_imu(mav0 / "imu0" / "data.csv", max_gap_s, reports)
    if required:
        raise InputError(f"{mav0}: no imu0/data.csv (the IMU stream is required)")
    from .assemble import empty_imu

    return empty_imu()


def _camera_calibration(mav0: Path, camchain: str | Path | None, T_imu_B: np.ndarray, sim: list[str]) -> dict:
    """``camera`` and ``T_BC`` from a Kalibr camchain, else from ``cam0/sensor.yaml`` (if any)."""
    cam_yaml = mav0 / "cam0" / "sensor.yaml"
    if camchain is not None:
        from .kalibr import read_kalibr_camchain

        kc = read_kalibr_camchain(camchain)
        return {"camera": kc.camera, "T_BC": kc.T_BC}
    if cam_yaml.is_file():
        cam, T_BS = read_camera_yaml(cam_yaml)
        _mark(load_yaml(cam_yaml), "images", sim)
        return {"camera": cam, "T_BC": T_imu_B @ T_BS}
    return {}


def _read_other_streams(mav0: Path, s: NsStreams, T_imu_B: np.ndarray, sim: list[str]) -> dict:
    """mag0, range0, vo0 and ground truth into ``s``; the calibration fields they carry."""
    calib_kw: dict = {}
    if (mav0 / "mag0").is_dir():
        s.mag, mag_yaml = _read_mag(mav0 / "mag0", s.reports)
        src = str(mav0 / "mag0" / "sensor.yaml")
        if mag_yaml.get("inclination_rad") is not None:
            calib_kw["mag_inclination_rad"] = number(mag_yaml, "inclination_rad", src)
        calib_kw["mag_declination_rad"] = number(mag_yaml, "declination_rad", src, 0.0)
        _mark(mag_yaml, "mag", sim)
    if (mav0 / "range0").is_dir():
        s.range, d = read_range_folder(mav0 / "range0", s.reports)
        src = str(mav0 / "range0" / "sensor.yaml")
        if "T_BS" in d:
            calib_kw["T_BR"] = T_imu_B @ matrix4(d["T_BS"], f"{src}: T_BS")
        calib_kw["range_min_m"] = number(d, "min_range", src, 0.2)
        calib_kw["range_max_m"] = number(d, "max_range", src, 6.0)
        check_range_limits(calib_kw["range_min_m"], calib_kw["range_max_m"], src)
        _mark(d, "range", sim)
    if (mav0 / "vo0" / "data.csv").is_file():
        s.vo = _read_vo(mav0 / "vo0" / "data.csv", s.reports)
        _mark(_yaml_if(mav0 / "vo0" / "sensor.yaml"), "vo", sim)
    gt = mav0 / "state_groundtruth_estimate0" / "data.csv"
    if gt.is_file():
        s.truth = _read_truth(gt, s.reports)
        _mark(_yaml_if(gt.parent / "sensor.yaml"), "truth", sim)
    return calib_kw


def _yaml_if(path: Path) -> dict:
    return load_yaml(path) if path.is_file() else {}


def _mark(d: dict, stream: str, sim: list[str]) -> None:
    if d.get("simulated") is True:
        sim.append(stream)


def _read_imu(path: Path, max_gap_s: float, reports: dict) -> dict:
    tab = finish(read_table(path, 7), "imu0")
    check_gyro(tab.values[:, 0:3], tab.units[1:4], str(path))
    check_acc(tab.values[:, 3:6], tab.units[4:7], str(path))
    n_gaps, i, dt_s = count_gaps(tab.t_ns, GAP_PERIODS)
    if dt_s > max_gap_s:
        raise InputError(f"{path}: line {int(tab.line_no[i])}: IMU gap of {dt_s:.3f} s (> {max_gap_s} s)")
    tab.report.gaps = n_gaps
    if n_gaps:
        log.warning("%s: %d IMU gaps longer than %g periods (longest %.3f s before line %d)",
                    path, n_gaps, GAP_PERIODS, dt_s, int(tab.line_no[i]))
    reports["imu0"] = tab.report.as_dict()
    return {"t_ns": tab.t_ns, "gyro_rad_s": tab.values[:, 0:3], "acc_m_s2": tab.values[:, 3:6]}


def _read_mag(folder: Path, reports: dict) -> tuple[dict, dict]:
    path = folder / "data.csv"
    d = _yaml_if(folder / "sensor.yaml")
    tab = finish(read_table(path, 4), "mag0")
    unit = next((u for u in tab.units[1:4] if u), str(d.get("unit", "")))
    field = tab.values[:, 0:3] * mag_factor_to_ut(unit, str(path))
    check_mag(field, str(path))
    reports["mag0"] = tab.report.as_dict()
    return {"t_ns": tab.t_ns, "field_B": field}, d


def read_range_folder(folder: Path, reports: dict) -> tuple[dict, dict]:
    """An ASL range0 folder (data.csv + sensor.yaml): ({t_ns, range_m}, sensor.yaml); its table
    report goes into ``reports["range0"]``."""
    path = folder / "data.csv"
    tab = finish(read_table(path, 2, nan_ok=(0,)), "range0")
    r = tab.values[:, 0].copy()
    bad = r < 0
    if bad.any():
        raise InputError(f"{path}: line {int(tab.line_no[np.argmax(bad)])}: negative range {r[bad][0]}")
    reports["range0"] = tab.report.as_dict()
    return {"t_ns": tab.t_ns, "range_m": r}, _yaml_if(folder / "sensor.yaml")


_VO_COLUMNS = ("p_x", "p_y", "p_z", "q_w", "q_x", "q_y", "q_z")


def _read_vo(path: Path, reports: dict) -> dict:
    tab = read_table(path, None if _has_header(path) else (8, 9))
    names = [n.replace("_VC", "") for n in tab.header]
    if len(names) > 1:
        missing = [c for c in _VO_COLUMNS if c not in names]
        if missing:
            raise InputError(f"{path}: header lacks column(s) {', '.join(missing)}")
        idx = [names.index(c) - 1 for c in _VO_COLUMNS]
    else:
        idx = list(range(7))
    seg_col = names.index("segment") - 1 if "segment" in names else (7 if tab.values.shape[1] > 7 and not names else None)
    lat_col = names.index("latency") - 1 if "latency" in names else None
    v = tab.values
    bad = unit_quaternion_rows(v[:, idx[3:7]])
    if seg_col is not None:
        seg = v[:, seg_col]
        bad |= ~np.isfinite(seg) | (seg != np.round(seg))
    tab = finish(tab.drop(bad, "quaternion not unit or segment not an integer"), "vo0")
    v = tab.values
    out = {"t_ns": tab.t_ns, "p_VC": v[:, idx[0:3]], "q_VC": v[:, idx[3:7]]}
    if seg_col is not None:
        out["segment"] = v[:, seg_col].astype(np.int64)
    if lat_col is not None:
        out["t_arrival_ns"] = tab.t_ns + np.round(v[:, lat_col]).astype(np.int64)
    reports["vo0"] = tab.report.as_dict()
    return out


def _has_header(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            first = f.readline().decode("utf-8", errors="replace")
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from e
    return first.startswith("#") and "," in first


def _read_truth(path: Path, reports: dict) -> dict:
    traj = read_trajectory(path, fmt="euroc_gt")
    reports["state_groundtruth_estimate0"] = traj.report
    return {"t_ns": traj.t_ns(), "p_WB": traj.p, "q_WB": traj.q_wxyz, "v_WB": traj.v, "b_a": traj.b_a,
            "b_g": traj.b_g}


def _read_images(cam0: Path, reports: dict) -> dict:
    """``cam0/data.csv`` rows ``t_ns,filename``; a row whose file is missing counts as malformed."""
    path = cam0 / "data.csv"
    try:
        lines = path.read_bytes().decode("utf-8", errors="replace").splitlines()
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from e
    rows = [(i, s.strip()) for i, s in enumerate(lines, 1) if s.strip() and not s.strip().startswith("#")]
    rep = ReadReport(rows=len(rows))
    t_ns, paths, line_no = [], [], []
    for i, text in rows:
        stamp, _, name = text.partition(",")
        try:
            t = parse_ns(stamp, "ns")
        except (ValueError, ArithmeticError):
            rep.malformed += 1
            rep.note(i, f"bad timestamp {stamp[:30]!r}")
            continue
        f = cam0 / "data" / name.strip()
        if not name.strip() or not f.is_file():
            rep.malformed += 1
            rep.note(i, f"image file {name.strip()!r} missing")
            continue
        t_ns.append(t)
        paths.append(str(f))
        line_no.append(i)
    tab = Table(path, [], [], [], np.array(t_ns, np.int64), np.arange(len(t_ns), dtype=float)[:, None],
                np.array(line_no, np.int64), rep)
    kept = finish(tab, "cam0")
    sel = kept.values[:, 0].astype(int).tolist()
    reports["cam0"] = rep.as_dict()
    return {"t_ns": kept.t_ns, "paths": tuple(paths[k] for k in sel)}


def write_asl(ds: Dataset, path: str | Path, overwrite: bool = False) -> Path:
    """Write ``ds`` as ``path/mav0/...`` as one output folder (:func:`uavpose.io.output_folder.output_folder`:
    built under a temporary name, then swapped in; an existing folder is replaced only with
    ``overwrite`` and only when uavpose wrote it). Returns the ``mav0`` folder."""
    path = Path(path)
    with output_folder(path, overwrite=overwrite) as tmp:
        write_mav0(ds, tmp / "mav0")
    return path / "mav0"


__all__ = ["read_asl", "write_asl", "mav0_folder", "read_range_folder"]
