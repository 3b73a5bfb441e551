"""Add SIMULATED range and magnetometer streams to a real recording from its ground truth
(EuRoC has neither sensor). The models are the simulator's (docs/design.md section 12,
:mod:`uavpose.sim.sensors`) applied to the truth poses interpolated at the sensor instants.

- Range (``RangeSimConfig``: 20 Hz, 1 cm noise, 2 % dropouts, 1 % spurious short echoes, NaN beyond
  30 deg tilt or outside [0.2, 6] m): a sensor at the body origin (lever arm zero) whose +z axis
  points down when the vehicle is at rest at the truth's first pose (``R_WB(t0)ᵀ (−e_z)``, so it
  suits any IMU mounting, e.g. EuRoC's x-up IMU). The ground is flat at the lowest truth height
  minus ``mount_offset_m`` (the sensor's height above the ground when the body sits lowest).
  Readings are rounded to float32, the precision ``sensor_msgs/Range`` carries, so a bag written
  from the result holds the same numbers as the folder.
- Magnetometer (``MagSimConfig``: 100 Hz, 50 uT, inclination 45 deg, declination -3 deg, 0.1 uT
  noise): the field of the truth's world frame read as ENU, rotated into B. It gives W's yaw the
  truth frame's heading (plus the declination); it is not the vehicle's real heading.

Truth poses are interpolated linearly in position and by slerp in attitude; sensor instants are
IMU stamps (every ``imu_rate / sensor_rate``-th) inside the truth's span. The new streams are
marked simulated (``meta["simulated"]`` names them; ``sensor.yaml`` gets ``simulated: true``)
and the summary says SIMULATED for each.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ..dataset import Dataset, MagStream, RangeStream, Truth
from ..errors import InputError
from ..geometry import quat_to_rot, rotation_with_z_along
from ..io import read_dataset
from ..io.asl_write import write_mav0
from ..io.atomic import atomic_write_text
from ..io.output_folder import check_output_path, output_folder
from ..io.truth import interpolate_poses, truth_from_file
from ..sim.config import MagSimConfig, RangeSimConfig
from ..sim.sensors import simulate_mag, simulate_range
from ..sim.trajectory import Kinematics

MOUNT_OFFSET_M = 0.3  # sensor height above the ground at the lowest truth pose [m] (> range min 0.2 m)
_STREAM_RANGE, _STREAM_MAG = 101, 102  # rng stream ids, apart from the simulator's


def _kinematics(truth: Truth, t_s: np.ndarray) -> Kinematics:
    """Pose-only kinematics for the sensor models (range and field need no rates)."""
    p, R = interpolate_poses(truth, t_s)
    zeros = np.zeros_like(p)
    return Kinematics(t_s, p, zeros, zeros, R, zeros)


def sensor_times(ds: Dataset, truth: Truth, rate_hz: float) -> np.ndarray:
    """IMU stamps every ``imu_rate / rate_hz`` samples inside the truth's span."""
    t = ds.imu.t_s
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    if dt <= 0:
        raise InputError("imu: fewer than two samples; no sensor instants to simulate at")
    stride = max(1, int(round(1.0 / (rate_hz * dt))))
    inside = t[(t >= truth.t_s[0]) & (t <= truth.t_s[-1])]
    if len(inside) < 2:
        raise InputError("truth: does not overlap the IMU stream")
    return inside[::stride]


def downward_T_BR(truth: Truth) -> np.ndarray:
    """``T_BR``: +z_R along the body's down direction at the truth's first pose, lever arm zero."""
    T = np.eye(4)
    T[:3, :3] = rotation_with_z_along(quat_to_rot(truth.q_WB[0]).T @ np.array([0.0, 0.0, -1.0]))
    return T


def simulated_range(ds: Dataset, truth: Truth, seed: int, cfg: RangeSimConfig = RangeSimConfig(),
                    mount_offset_m: float = MOUNT_OFFSET_M) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict]:
    """Range times, float32-rounded readings [m], ``T_BR`` and a description (module docstring)."""
    t = sensor_times(ds, truth, cfg.rate_hz)
    T_BR = downward_T_BR(truth)
    ground_z_m = float(truth.p_WB[:, 2].min() - mount_offset_m)
    stream = simulate_range(_kinematics(truth, t), cfg, T_BR, ground_z_m, np.random.default_rng([seed, _STREAM_RANGE]))
    r = stream.range_m.astype(np.float32).astype(np.float64)  # sensor_msgs/Range precision
    info = {"SIMULATED": True, "model": "uavpose.sim.sensors.simulate_range", "config": dataclasses.asdict(cfg),
            "samples": int(len(t)), "valid": int(np.isfinite(r).sum()), "ground_z_m": ground_z_m,
            "mount_offset_m": mount_offset_m, "T_BR": T_BR.tolist(), "float32": True}
    return t, r, T_BR, info


def simulated_mag(ds: Dataset, truth: Truth, seed: int, cfg: MagSimConfig = MagSimConfig()) -> tuple[np.ndarray, np.ndarray, dict]:
    """Magnetometer times and field [uT] in B from the truth attitude (module docstring)."""
    t = sensor_times(ds, truth, cfg.rate_hz)
    stream = simulate_mag(_kinematics(truth, t), cfg, np.random.default_rng([seed, _STREAM_MAG]))
    info = {"SIMULATED": True, "model": "uavpose.sim.sensors.simulate_mag", "config": dataclasses.asdict(cfg),
            "samples": int(len(t)), "note": "field of the truth's world frame read as ENU"}
    return t, stream.field_B, info


def augmented_dataset(ds: Dataset, truth: Truth, range_: bool = True, mag: bool = False,
                      seed: int = 0) -> tuple[Dataset, dict]:
    """``ds`` with the truth and the simulated streams added; returns it and the summary."""
    if not (range_ or mag):
        raise InputError("augment: nothing to add (ask for --range and/or --mag)")
    sim = set(ds.meta.get("simulated_streams", [])) if ds.meta.get("simulated") is not True else {"imu"}
    calib_kw: dict = {}
    new: dict = {"truth": truth}
    summary: dict = {"streams": {}}
    if range_:
        t, r, T_BR, info = simulated_range(ds, truth, seed)
        new["range"] = RangeStream(t, r)
        lo, hi = RangeSimConfig().min_m, RangeSimConfig().max_m
        calib_kw.update(T_BR=T_BR, range_min_m=lo, range_max_m=hi)
        summary["streams"]["range"] = info
        sim.add("range")
    if mag:
        t, field_B, info = simulated_mag(ds, truth, seed)
        new["mag"] = MagStream(t, field_B, "uT")
        m = MagSimConfig()
        calib_kw.update(mag_inclination_rad=float(np.radians(m.inclination_deg)),
                        mag_declination_rad=float(np.radians(m.declination_deg)))
        summary["streams"]["mag"] = info
        sim.add("mag")
    meta = {**ds.meta, "simulated": sorted(sim), "simulated_streams": sorted(sim)}
    out = dataclasses.replace(ds, calib=dataclasses.replace(ds.calib, **calib_kw), meta=meta, **new)
    summary["simulated_streams"] = sorted(sim)
    summary["SIMULATED"] = ", ".join(f"{s} SIMULATED" for s in sorted(sim))
    return out, summary


def augment(input_path: str | Path, out_dir: str | Path, range: bool = True, mag: bool = False, seed: int = 0,
            gt: str | Path | None = None, overwrite: bool = False) -> dict:
    """Read ``input_path``, add SIMULATED streams from its truth (or ``gt``), write an ASL folder.

    Writes ``out_dir/mav0/...`` and ``out_dir/augment.json`` (the returned summary) as one output
    folder (:func:`uavpose.io.output_folder.output_folder`: never the input, nor inside or above it). The truth is written too
    (``state_groundtruth_estimate0``), so a later ``uavpose run out_dir`` finds it.
    """
    check_output_path(out_dir, (input_path, gt), overwrite)
    ds = read_dataset(input_path)
    truth = truth_from_file(gt, ds.t0_ns) if gt is not None else ds.truth
    if truth is None:
        raise InputError(f"{input_path}: no ground truth in the recording; give one with --gt FILE")
    aug, summary = augmented_dataset(ds, truth, range, mag, seed)
    summary.update({"input": str(input_path), "out": str(out_dir), "seed": int(seed),
                    "truth_source": str(gt) if gt is not None else "the recording's own"})
    with output_folder(out_dir, (input_path, gt), overwrite) as tmp:
        write_mav0(aug, tmp / "mav0")
        atomic_write_text(tmp / "augment.json", json.dumps(summary, indent=2))
    return summary
