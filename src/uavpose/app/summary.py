"""``summary.json`` of ``uavpose run``: what each stream gave and the filter did with it, the
alignment, the scale and the update counts (conventions in :mod:`uavpose.app.run`)."""

from __future__ import annotations

import numpy as np

from ..config import Config
from ..dataset import Dataset
from ..geometry import quat_to_rot, rots_to_rpy
from ..pipeline import RunResult
from .stream_checks import clipped_axes, vo_coverage_problem, vo_outside_imu


def stream_summary(ds: Dataset, res: RunResult) -> dict:
    """Per stream: the reader's row counts and what the filter did with each sample.

    ``read`` = samples in the dataset = used + gated + unused + late + dropped. Samples at or
    before the filter's start (alignment window and before) count as ``unused`` and also as
    ``before_filter``, except the IMU's window samples, which the alignment used."""
    k_start = len(ds.imu) - len(res.t_s)
    t_start = float(ds.imu.t_s[k_start - 1]) if k_start > 0 else -np.inf  # the filter's start time
    reports = ds.meta.get("read_report", {})
    out: dict = {}
    n_imu = len(ds.imu)
    n_before_window = int(np.searchsorted(ds.imu.t_s, res.alignment.window.t_start_s))
    out["imu"] = {"read": n_imu, "used": n_imu - n_before_window, "gated": 0, "unused": n_before_window,
                  "late": 0, "dropped": 0, "used_alignment": n_imu - n_before_window - res.counts["imu"].used}
    for name in ("range", "vo", "mag"):
        stream = getattr(ds, name)
        if stream is None:
            continue
        c = res.counts[name]
        before = len(stream) - c.read if name != "vo" else 0
        out[name] = {"read": len(stream), "used": c.used, "gated": c.gated, "unused": c.unused + before,
                     "late": c.late, "dropped": c.dropped, "before_filter": int((stream.t_s <= t_start).sum())}
    if "zupt" in res.counts and res.counts["zupt"].read:  # stillness updates (aiding/still.py): its own stream
        out["zupt"] = vars(res.counts["zupt"]) | {"source": "IMU stillness detector"}
    for key, rep in reports.items():
        name = {"imu0": "imu", "range0": "range", "vo0": "vo", "mag0": "mag", "state_groundtruth_estimate0": "truth",
                "cam0": "images"}.get(key, key)
        out.setdefault(name, {})["file"] = {k: rep[k] for k in ("rows", "used", "malformed", "duplicate", "backwards", "gaps") if k in rep}
    return out


def alignment_summary(res: RunResult, ds: Dataset, cfg: Config) -> dict:
    """The window (dataset seconds, seconds since the first IMU stamp) and the aligned state."""
    w = res.alignment.window
    imu0 = float(ds.imu.t_s[0])
    R = quat_to_rot(res.q_WB[0])
    rpy = np.degrees(rots_to_rpy(R[None])[0])
    sd = res.sigma[0]
    return {"window_s": [w.t_start_s, w.t_end_s], "window_since_first_imu_s": [w.t_start_s - imu0, w.t_end_s - imu0],
            "in_motion": w.in_motion, "still_under_vibration": w.vibrating,
            "roll_deg": float(rpy[0]), "pitch_deg": float(rpy[1]), "yaw_deg": float(rpy[2]),
            "q_WB": res.q_WB[0].tolist(), "b_a_m_s2": res.b_a[0].tolist(), "b_g_rad_s": res.b_g[0].tolist(),
            "sigma_theta_deg": np.degrees(sd[3:6]).tolist(), "sigma_b_a_m_s2": sd[9:12].tolist(),
            "sigma_b_g_rad_s": sd[12:15].tolist(), "used_magnetometer": res.alignment.used_magnetometer,
            "yaw_source": "magnetometer" if res.alignment.used_magnetometer else "none: W's yaw is the body's at alignment"}


def scale_summary(res: RunResult) -> dict:
    """The scale in use (or the WLS one while not accepted), its pairs and when fusion began."""
    sc = res.scale
    lam, sig = sc.value_or_wls
    return {"estimate": sc.value if sc.value is not None else (lam if np.isfinite(lam) else None),
            "sigma": float(sig) if np.isfinite(sig) else None, "pairs": sc.n_used,
            "pairs_total": len(sc.pairs), "accepted": sc.accepted,
            "accepted_wide": sc.accepted_wide, "fusing_since_s": sc.fusing_since_s}


def time_offset_summary(res: RunResult) -> dict:
    """The camera-IMU time offset t_d (docs/design.md 3.9): the estimate and its sigma at the end
    (the prior while no VO pose was fused; the fixed value when it is no state), the prior."""
    v = res.config.vision
    estimated = v.time_offset_sigma_s > 0.0
    _, value, sigma = res.time_offset[-1] if res.time_offset else (None, v.time_offset_s, v.time_offset_sigma_s)
    return {"estimate_s": float(value), "sigma_s": float(sigma) if estimated else None, "estimated": estimated,
            "updates": len(res.time_offset), "prior_s": v.time_offset_s, "prior_sigma_s": v.time_offset_sigma_s,
            "convention": "a VO pose stamped t (camera clock) shows the body at t + t_d (IMU clock)"}


def fusion_warnings(ds: Dataset, res: RunResult) -> list[str]:
    """What a user must hear about a run: a source that was given and never fused (and why), a
    VO map that jumped, a range sensor that stuck, IMU samples skipped or clipped, a corrupt file."""
    out, c = [], res.counts
    if ds.vo is not None and len(ds.vo) and c["vo"].used == 0:
        v = c["vo"]
        why = vo_coverage_problem(ds) or ("the scale was never accepted (" + f"{res.scale.n_used} of {len(res.scale.pairs)} height-change "
               "pairs used: no range sensor, no climb within its reach, or too few pairs)" if not res.scale.accepted
               else f"{v.gated} gated, {v.unused} unused, {v.late} late, {v.dropped} malformed")
        out.append(f"VO: none of its {len(ds.vo)} poses was fused: {why}; the position is the INS's alone")
    elif ds.vo is not None and len(ds.vo) and (why := vo_coverage_problem(ds)):  # its attitude alone, worthless
        out.append(f"VO: its {len(ds.vo)} pose(s) gave no position: {why}; the position is the INS's alone")
    elif ds.vo is not None and len(ds.vo) and res.scale.fusing_since_s is None:  # vision.scale_mode "state"
        out.append(f"VO: only its attitude was fused: lambda's prior was never known ({res.scale.n_used} of "
                   f"{len(res.scale.pairs)} height-change pairs used: no range sensor, no climb within its reach, "
                   "or too few pairs); the position is the INS's alone")
    elif ds.vo is not None and (n_out := vo_outside_imu(ds)):
        out.append(f"VO: {n_out} of its {len(ds.vo)} poses lie outside the IMU's time span and were not fused")
    if ds.range is not None and len(ds.range) and c["range"].used == 0:
        r = c["range"]
        out.append(f"range: none of its {len(ds.range)} readings was fused ({r.unused} not valid: non-finite, out "
                   f"of [range_min_m, range_max_m] or tilted; {r.gated} gated)")
    if res.vo_resets:
        out.append(f"VO: rejected for vision.vo_reset_after_s {len(res.vo_resets)} time(s), its frame moved at "
                   f"t = {', '.join(f'{t:.2f}' for t in res.vo_resets[:5])} s (a map jump)")
    if res.range_stuck_at:
        out.append(f"range: the sensor stuck {len(res.range_stuck_at)} time(s), first at t = {res.range_stuck_at[0]:.2f} s")
    if res.covariance_repairs:
        out.append(f"filter: its covariance was repaired after {res.covariance_repairs} prediction(s) (not positive "
                   "semi-definite): the filter's sigmas may be too small there")
    if c["imu"].dropped:
        out.append(f"imu: {c['imu'].dropped} sample(s) beyond the sensor's range skipped")
    if res.alignment.window.in_motion:
        w = res.alignment.window
        out.append(f"alignment: no static window, aligned in motion on [{w.t_start_s:.2f}, {w.t_end_s:.2f}] s (the "
                   "steadiest accelerometer norm): roll and pitch within a few degrees, the gyro bias unknown at start")
    out += clipped_axes(ds)
    out += damaged_file_warnings(ds)
    return out


def run_summary(ds: Dataset, res: RunResult, cfg: Config, sources: dict, imu_source: str, range_axis: str,
                align_window) -> dict:
    """``summary.json`` of a run without its replay, front end and truth blocks (:mod:`uavpose.app.run`);
    ``warnings`` only when there are some."""
    sim = sorted(set(ds.meta.get("simulated_streams", [])))
    warnings = fusion_warnings(ds, res)
    return ({"warnings": warnings} if warnings else {}) | {
        "dataset": ds.name, "t0_ns": int(ds.t0_ns), "sources": sources,
        "time": "files carry absolute seconds t0_ns*1e-9 + t_s; t_s below: seconds since t0_ns",
        "simulated_streams": sim,
        "SIMULATED": ", ".join(f"{s} SIMULATED" for s in sim) if sim else "none",
        "output": {"poses": int(len(res.t_s)), "rate_hz": float(1.0 / np.mean(np.diff(res.t_s))) if len(res.t_s) > 1 else 0.0,
                   "imu_gaps": int(res.imu_gap.sum())},
        "streams": stream_summary(ds, res),
        "alignment": {**alignment_summary(res, ds, cfg), "window_given": align_window is not None},
        "scale": scale_summary(res),
        "time_offset": time_offset_summary(res),
        "range_axis": range_axis if ds.range is not None else None,
        "imu_noise_source": imu_source,
        "updates": {k: dict(v) for k, v in res.update_counts.items()},
        "stillness": res.stillness,
    }


__all__ = ["alignment_summary", "fusion_warnings", "run_summary", "scale_summary", "stream_summary",
           "time_offset_summary"]


def damaged_file_warnings(ds: Dataset) -> list[str]:
    """The reader's word on a damaged input: truncated (with the bytes parsed) or corrupt."""
    source, cut = ds.meta.get("source", "input"), ds.meta.get("file_truncated")
    if cut:
        got = (f"{cut['bytes_read']} of {cut['bytes_total']} bytes parsed" if cut.get("bytes_read") is not None
               else f"file of {cut['bytes_total']} bytes")
        return [f"{source}: truncated or corrupt file ({cut['reason']}; {got}), only what parsed was used"]
    if ds.meta.get("file_corrupt"):
        return [f"{source}: corrupt file, only what parsed was used"]
    return []
