"""``uavpose run``: a real recording through the pipeline, and its run folder.

:func:`run_recording` reads the recording (ASL folder, ROS bag or ULog), adds what the flags give
(an external VO trajectory, ground truth, a range stream, a calibration), resolves the config,
runs :func:`uavpose.pipeline.run_pipeline` and writes the files :mod:`uavpose.eval.run_files`
describes, plus ``summary.json``, ``metrics.json`` (with truth) and ``report.html``.

Conventions (documented here once):

- **Time.** Inside, seconds since the dataset's epoch ``t0_ns``. Written files (``trajectory.tum``,
  ``groundtruth.tum``, the ``t`` column of the csv files) carry the recording's absolute time,
  ``t0_ns * 1e-9 + t_s``, printed exactly from the int64 stamps, so evo associates our TUM output
  with the truth files of the dataset as they are. ``--align-window T0 T1`` is in seconds since
  the first IMU stamp.
- **External VO** (TUM, ORB-SLAM3, KITTI with times, EuRoC csv; :func:`uavpose.io.read_trajectory`):
  camera poses in V, arbitrary scale, on the recording's clock (TUM files of ORB-SLAM2 hold
  absolute seconds; they are put on the dataset's epoch).
- **IMU noise.** The recording's own noise densities (``imu0/sensor.yaml``, Kalibr) replace the
  filter's default ``imu`` section unless the ``--config`` file has an ``imu`` section.
- **VO noise.** Unless the ``--config`` file sets ``vision.sigma_p_m`` or ``sigma_theta_rad``, a
  recording's VO is fused with :data:`RECORDING_VO_SIGMA_P_M` and :data:`RECORDING_VO_SIGMA_THETA_RAD`
  (the filter's defaults are the paper's outdoor VO, a simulated one): conservative for a VO
  that tracks a room or a building, its NIS below the chi-square mean (docs/design.md 13.16).
  A recording whose VO is uavpose's emulator (``uavpose simulate``: ``vo0/sensor.yaml`` says
  ``simulated: true``) keeps the filter's defaults, the emulator's own size.
- **Magnetometer heading.** Without a VO (and unless the config file says), the magnetometer's
  heading is fused in flight too (``vision.use_mag_heading``, the yaw-only model): it is then the
  only aid of the yaw.
- **IMU rate.** The declared one (config file, sensor.yaml, default) unless the stamps' median
  interval disagrees by more than 1 %: then the measured one (:mod:`uavpose.app.rates`); a rate the
  config file sets is kept, with a warning when the stamps disagree by more than 10 %.
- **Range axis.** From ``calib.T_BR``; without one, from gravity in the static window: +z_R along
  the mean specific force's opposite ``-f/|f|`` (the downward direction in B at alignment), lever
  arm zero.
- **Truth frame for Table 2.** The truth is put in W by W's own definition (origin and yaw of the
  body at alignment, docs/design.md 2): the translation and the rotation about z that map the truth's
  pose at the filter's first output onto the estimate's; the Table 2 blocks of fused, VO and INS
  are then taken without further alignment (as ``demo``). ``ate_se3_rmse_m`` is the SE(3)
  Umeyama-aligned ATE of the fused trajectory, no scale correction.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import yaml

from ..align import StaticWindow, not_static_because
from ..align_motion import find_alignment_window
from ..config import Config, load_yaml
from ..dataset import Calibration, Dataset, RangeStream, VoStream, check_range_limits
from ..errors import InputError
from ..io import read_dataset, read_trajectory
from ..io.assemble import to_seconds
from ..io.output_folder import output_folder
from ..io.trajectory import Trajectory
from ..io.truth import truth_from_file
from ..pipeline import run_pipeline
from ..replay import replay_scale_phase
from .declination import check_declination, resolve_declination, with_declination, yaw_reference
from .rates import resolve_imu_rate
from .run_folder import RunFiles, write_run_folder
from .scoring import recording_scores, truth_in_world
from .sensor_report import format_sensor_report, sensor_report, sensor_warnings, stillness_line, unused_warnings
from .summary import run_summary


RECORDING_VO_SIGMA_P_M = 0.1  # [m]; chosen on V1_01 with SVO 2.0 / 3 and ICE-BA stereo / 7 (docs/design.md 13.16)
RECORDING_VO_SIGMA_THETA_RAD = math.radians(1.0)  # [rad]


def read_calibration(path: str | Path) -> Calibration:
    """The calibration of an ASL folder (``sensor.yaml`` files; data files optional)."""
    from ..io.asl import read_asl

    return read_asl(path, images=False, require_imu=False).calib


def read_camera_extrinsic(path: str | Path) -> np.ndarray:
    """``T_BC`` from a Kalibr camchain yaml (its cam0) or an ASL folder's ``cam0/sensor.yaml``."""
    from ..io.kalibr import read_kalibr_camchain

    p = Path(path)
    if p.is_dir():
        calib = read_calibration(p)
        if calib.camera is None:
            raise InputError(f"{p}: no cam0/sensor.yaml, so no camera extrinsic")
        return calib.T_BC
    if not p.is_file():
        raise InputError(f"{p}: no such file or folder")
    return read_kalibr_camchain(p).T_BC


def read_input(input_path: str | Path, calib: Calibration | None, topics: dict | None = None,
               skip_topics: tuple[str, ...] = ()) -> Dataset:
    """The recording; ``calib`` (when given) replaces what the recording carries; ``topics`` (role ->
    topic) and ``skip_topics`` go to a bag's or ULog's reader (``--topic``, ``--skip-topic``)."""
    from ..io import dataset_format

    path = Path(input_path)
    if not path.exists():
        raise InputError(f"{path}: no such file or folder")
    fmt = dataset_format(path)
    picks = ({"topics": topics} if topics else {}) | ({"skip_topics": tuple(skip_topics)} if skip_topics else {})
    if fmt == "asl":
        if picks:
            raise InputError(f"{path}: --topic and --skip-topic apply to a ROS bag or a ULog, not an ASL folder")
        ds = read_dataset(path)
        return ds if calib is None else dataclasses.replace(ds, calib=calib)
    return read_dataset(path, **picks, **({"calib": calib} if calib is not None else {}))


def vo_from_file(path: str | Path, t0_ns: int, fmt: str = "auto") -> tuple[VoStream, dict]:
    """An external VO trajectory (camera poses in V) as a :class:`VoStream` on the epoch ``t0_ns``."""
    traj = read_trajectory(path, fmt=fmt)
    if traj.t0_ns is None:
        raise InputError(f"{path}: VO trajectory without time stamps (a KITTI file needs its times file)")
    traj = traj.with_epoch(t0_ns)
    try:
        return VoStream(traj.t_s, traj.p, traj.q_wxyz), dict(traj.report)
    except InputError as e:
        raise InputError(f"{path}: {e}") from e


def frontend_vo(ds: Dataset) -> tuple[Dataset, dict]:
    """``ds`` with its VO from :mod:`uavpose.vo` on its own frames (``cam0``), and the VO summary."""
    from ..vo.images import vo_from_images

    if ds.images is None or len(ds.images) == 0:
        raise InputError(f"{ds.name}: --vo-frontend needs camera frames (cam0), the recording has none")
    if ds.calib.camera is None:
        raise InputError(f"{ds.name}: --vo-frontend needs the camera model (cam0/sensor.yaml or --calib)")
    gyro = None
    if len(ds.imu) >= 2:  # the gyro as the VO's rotation prior (a start only: uavpose.vo.gyro)
        from ..vo.gyro import GyroPrior
        gyro = GyroPrior(ds.imu.t_s, ds.imu.gyro_rad_s, ds.calib.T_BC)
    stream, summary = vo_from_images(ds.images, ds.calib.camera, gyro=gyro)
    if len(stream) == 0:
        raise InputError(f"{ds.name}: the VO front end tracked none of {summary['frames_read']} frames")
    keep = ("frames_read", "tracked", "lost", "not_initialized", "segments", "ms_total_mean", "ms_total_median")
    return dataclasses.replace(ds, vo=stream), {k: summary[k] for k in keep}


def range_from_folder(path: str | Path, t0_ns: int) -> tuple[RangeStream, dict, dict]:
    """An ASL ``range0`` folder (or its ``data.csv``): stream, sensor.yaml content, read report."""
    from ..io.asl import read_range_folder

    p = Path(path)
    folder = p.parent if p.is_file() else p
    if p.is_file() and p.name != "data.csv":
        raise InputError(f"{p}: --range takes an ASL range0 folder or its data.csv")
    if not (folder / "data.csv").is_file():
        raise InputError(f"{folder}: no data.csv (expected an ASL range0 folder)")
    reports: dict = {}
    raw, sensor = read_range_folder(folder, reports)
    try:
        stream = RangeStream(to_seconds(raw["t_ns"], t0_ns), raw["range_m"])
    except InputError as e:
        raise InputError(f"{folder / 'data.csv'}: {e}") from e
    return stream, sensor, reports.get("range0", {})


def resolve_config(config_path: str | Path | None, ds: Dataset,
                   has_vo: bool | None = None) -> tuple[Config, str, dict]:
    """The config, where its IMU noise came from (module docstring) and its IMU rate's record
    (:func:`uavpose.app.rates.resolve_imu_rate`). ``has_vo``: whether a VO is to be fused (None:
    whether ``ds`` has one; a live session says so before its first pose)."""
    cfg = load_yaml(Config, config_path) if config_path is not None else Config()
    raw = (yaml.safe_load(Path(config_path).read_text()) or {}) if config_path is not None else {}
    n = ds.calib.imu_noise
    sets_rate = isinstance(raw.get("imu"), dict) and "rate_hz" in raw["imu"]
    if "imu" in raw:
        source, rate_by = f"config file {config_path}", (f"config file {config_path}" if sets_rate else "filter default")
    elif n is None:
        source, rate_by = "filter defaults (the recording gives no IMU noise)", "filter default"
    else:
        cfg = dataclasses.replace(cfg, imu=dataclasses.replace(
            cfg.imu, accelerometer_noise_density=n.accelerometer_noise_density,
            accelerometer_random_walk=n.accelerometer_random_walk, gyroscope_noise_density=n.gyroscope_noise_density,
            gyroscope_random_walk=n.gyroscope_random_walk, rate_hz=n.rate_hz))
        source = rate_by = "the recording's IMU calibration"
    cfg, rate = resolve_imu_rate(cfg, ds, sets_rate, rate_by)
    vision = raw.get("vision") if isinstance(raw.get("vision"), dict) else {}
    if not {"sigma_p_m", "sigma_theta_rad"} & set(vision) and "vo" not in ds.meta.get("simulated_streams", ()):
        cfg = dataclasses.replace(cfg, vision=dataclasses.replace(
            cfg.vision, sigma_p_m=RECORDING_VO_SIGMA_P_M, sigma_theta_rad=RECORDING_VO_SIGMA_THETA_RAD))
    sets_heading = "use_mag_heading" in vision
    has_vo = ds.vo is not None if has_vo is None else has_vo
    if ds.mag is not None and not has_vo and not sets_heading and cfg.align.use_magnetometer:
        cfg = dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, use_mag_heading=True))
    return cfg, source, rate


def check_align_window(align_window: tuple[float, float] | None) -> None:
    """What ``--align-window T0 T1`` must be before the recording is read: finite, 0 <= T0 < T1."""
    if align_window is None:
        return
    t0, t1 = (float(v) for v in align_window)
    if not (math.isfinite(t0) and math.isfinite(t1) and 0.0 <= t0 < t1):
        raise InputError(f"--align-window: need finite 0 <= T0 < T1 (seconds since the first IMU stamp), got {t0} {t1}")


def static_window(ds: Dataset, cfg: Config, align_window: tuple[float, float] | None) -> StaticWindow:
    """``--align-window`` (seconds since the first IMU stamp) on the dataset clock, or detected."""
    if align_window is None:
        return find_alignment_window(ds.imu, cfg)
    t0, t1 = (float(v) for v in align_window)
    t_imu = ds.imu.t_s
    span = float(t_imu[-1] - t_imu[0])
    if not (0.0 <= t0 < t1 <= span):
        raise InputError(f"--align-window: need 0 <= T0 < T1 <= {span:.3f} s (seconds since the first IMU "
                         f"stamp), got {t0} {t1}")
    window = StaticWindow(t0 + float(t_imu[0]), t1 + float(t_imu[0]))
    why = not_static_because(ds.imu, window, cfg)
    if why is not None:
        raise InputError(f"--align-window {t0:g} {t1:g}: not a static window: {why} (the thresholds are "
                         "align.* in the config)")
    return window


def range_axis_from_gravity(ds: Dataset, window: StaticWindow) -> np.ndarray:
    """``T_BR`` with +z_R along ``-f/|f|`` (down in B) over the static window; lever arm zero."""
    i0, i1 = np.searchsorted(ds.imu.t_s, [window.t_start_s, window.t_end_s])
    f = ds.imu.acc_m_s2[i0:max(i1, i0 + 1)].mean(axis=0)
    z_R = -f / np.linalg.norm(f)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z_R[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x_R = np.cross(helper, z_R)
    x_R /= np.linalg.norm(x_R)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x_R, np.cross(z_R, x_R), z_R])
    return T


def run_recording(input_path: str | Path, out_dir: str | Path, vo: str | Path | None = None,
                  gt: str | Path | None = None, range_path: str | Path | None = None,
                  config_path: str | Path | None = None, align_window: tuple[float, float] | None = None,
                  vo_format: str = "auto", calib_path: str | Path | None = None,
                  overwrite: bool = False, replay: bool = False, vo_frontend: bool | None = None,
                  announce=None, declination_deg: float | None = None, topics: dict | None = None,
                  skip_topics: tuple[str, ...] = ()) -> dict:
    """Run a recording and write its run folder; returns the summary (also ``summary.json``).

    The folder is built beside ``out_dir`` under a temporary name and renamed at the end, so a
    failed run leaves nothing. ``calib_path``: an ASL folder whose ``sensor.yaml`` files give the
    calibration (a bag carries none). ``replay``: OFFLINE, the output before the VO's position
    was first fused from a second pass with the buffered VO poses
    (:func:`uavpose.replay.replay_scale_phase`), labelled ``replay.offline`` and ``flag_replayed``;
    the headline metrics stay the causal run's. False (default): the causal output only.
    ``vo_frontend``: run :mod:`uavpose.vo` on the recording's cam0 frames and fuse its poses;
    None (default) does so when the recording has images and no VO (no ``vo`` file, no vo0).
    ``announce``: called with the sensor report's text before the filter runs
    (:mod:`uavpose.app.sensor_report`).
    ``declination_deg``: the magnetic declination to apply; None finds one (:mod:`uavpose.app.declination`).
    ``topics`` / ``skip_topics``: a bag's or ULog's topic per role and topics left out (:func:`read_input`).
    """
    inputs = (input_path, vo, gt, range_path, config_path, calib_path)
    if config_path is not None:
        load_yaml(Config, config_path)  # a config that cannot work is refused before the recording is read
    check_align_window(align_window)
    check_declination(declination_deg)
    with output_folder(out_dir, inputs, overwrite) as tmp:
        summary, write = _fuse_recording(input_path, vo, gt, range_path, config_path, align_window, vo_format,
                                         calib_path, replay, vo_frontend, announce, declination_deg,
                                         (topics or {}, tuple(skip_topics)))
        write(tmp)
    return summary


def _fuse_recording(input_path, vo, gt, range_path, config_path, align_window, vo_format, calib_path, replay,
                    vo_frontend, announce, declination_deg=None, picks=({}, ())):
    """The summary, and the writer of the run folder (called inside the output folder)."""
    ds, sources, frontend = _assemble(input_path, vo, gt, range_path, calib_path, vo_format, vo_frontend, picks)
    decl = resolve_declination(ds, input_path, declination_deg)
    ds = with_declination(ds, decl)
    cfg, imu_source, rate = resolve_config(config_path, ds)
    sensors = sensor_report(ds, cfg, sources)
    if announce is not None:
        announce(format_sensor_report(sensors, stillness_line(ds, cfg)))
    window = static_window(ds, cfg, align_window)
    range_axis = "calibration T_BR"
    if ds.range is not None and ds.calib.T_BR is None:
        ds = dataclasses.replace(ds, calib=dataclasses.replace(ds.calib, T_BR=range_axis_from_gravity(ds, window)))
        range_axis = "gravity in the static window (+z_R = -f/|f|, lever arm zero)"
    causal = run_pipeline(ds, cfg, align_window=window)
    res, replayed = (replay_scale_phase(ds, cfg, causal) if replay else (causal, None))
    summary = run_summary(ds, res, cfg, sources, imu_source, range_axis, align_window)
    summary["imu_rate"] = {k: v for k, v in rate.items() if k != "warning"}
    summary["sensors"] = sensors
    warnings = ([rate["warning"]] if rate["warning"] else []) + sensor_warnings(ds) + summary.pop("warnings", [])
    warnings += unused_warnings(summary["streams"], cfg, {"vo": scale_phase_poses(ds, res)})
    if warnings:
        summary = {"warnings": warnings} | summary
    mask = replayed.pop("mask") if replayed else None
    summary["replay"] = ({**replayed, "offline": True} if replayed else {"replayed": False})
    summary["yaw_reference"] = yaw_reference(decl, res.alignment.used_magnetometer)
    if frontend is not None:
        summary["vo_frontend"] = frontend
    truth_W, metrics = None, None
    if ds.truth is not None:
        truth_W = truth_in_world(ds.truth, causal)
        summary["metrics"] = recording_scores(truth_W, ds.truth, causal)  # the headline: causal
        if res is not causal:
            summary["metrics"]["ate_se3_rmse_m_offline_replay"] = recording_scores(truth_W, ds.truth, res)["ate_se3_rmse_m"]
        metrics = {"table2": summary["metrics"]["table2"], "ate_se3_rmse_m": summary["metrics"]["ate_se3_rmse_m"]}
    gt_file = None if truth_W is None else Trajectory(truth_W.t_s, truth_W.p, truth_W.q_wxyz, ds.t0_ns)
    files = RunFiles(config=cfg, summary=summary, metrics=metrics, groundtruth=gt_file, replayed=mask)
    return summary, lambda tmp: write_run_folder(tmp, res, ds.t0_ns, files)


def scale_phase_poses(ds: Dataset, res) -> int:
    """VO poses after the filter's start and before the first one fused (the scale phase; all of
    them when the scale was never accepted)."""
    if ds.vo is None or len(res.t_s) == 0:
        return 0
    end = res.scale.fusing_since_s if res.scale.fusing_since_s is not None else np.inf
    return int(((ds.vo.t_s > res.t_s[0] - 1e-9) & (ds.vo.t_s < end)).sum())


def _assemble(input_path, vo, gt, range_path, calib_path, vo_format, vo_frontend,
              picks=({}, ())) -> tuple[Dataset, dict, dict | None]:
    """The recording with what the flags add; where each stream came from; the front end's summary."""
    calib = read_calibration(calib_path) if calib_path is not None else None
    ds = read_input(input_path, calib, *picks)
    sources = {"input": str(input_path)}
    if vo is not None:
        vo_stream, rep = vo_from_file(vo, ds.t0_ns, vo_format)
        ds = dataclasses.replace(ds, vo=vo_stream, meta={**ds.meta, "read_report": {**ds.meta.get("read_report", {}), "vo0": rep}})
        sources["vo"] = str(vo)
    frontend = None
    if vo_frontend or (vo_frontend is None and ds.vo is None and ds.images is not None):
        ds, frontend = frontend_vo(ds)
        sources["vo"] = "uavpose.vo front end on cam0"
    if "vo" in sources:  # a VO of its own: not the recording's simulated one
        sim = [k for k in ds.meta.get("simulated_streams", []) if k != "vo"]
        ds = dataclasses.replace(ds, meta={**ds.meta, "simulated_streams": sim})
    if gt is not None:
        ds = dataclasses.replace(ds, truth=truth_from_file(gt, ds.t0_ns))
        sources["truth"] = str(gt)
    if range_path is not None:
        ds = _with_range(ds, range_path)
        sources["range"] = str(range_path)
    return ds, sources, frontend


def _with_range(ds: Dataset, range_path: str | Path) -> Dataset:
    """``ds`` with the range stream of an ASL ``range0`` folder, its sensor.yaml in the calibration."""
    stream, sensor, rep = range_from_folder(range_path, ds.t0_ns)
    kw = {}
    if "T_BS" in sensor:
        from ..io.asl_yaml import matrix4

        kw["T_BR"] = matrix4(sensor["T_BS"], f"{range_path}: T_BS")
    for key, field in (("min_range", "range_min_m"), ("max_range", "range_max_m")):
        if key in sensor:
            kw[field] = float(sensor[key])
    check_range_limits(kw.get("range_min_m", ds.calib.range_min_m), kw.get("range_max_m", ds.calib.range_max_m),
                       f"{range_path}: sensor.yaml")
    ds = dataclasses.replace(ds, range=stream, calib=dataclasses.replace(ds.calib, **kw),
                             meta={**ds.meta, "read_report": {**ds.meta.get("read_report", {}), "range0": rep}})
    if sensor.get("simulated") is True:
        ds.meta["simulated_streams"] = sorted(set(ds.meta.get("simulated_streams", [])) | {"range"})
    return ds


__all__ = ["run_recording", "vo_from_file", "frontend_vo", "range_from_folder", "resolve_config",
           "range_axis_from_gravity", "read_calibration", "read_camera_extrinsic"]
