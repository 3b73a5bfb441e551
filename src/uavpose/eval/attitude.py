"""Attitude-only comparison of estimates with a reference (``uavpose eval --attitude-only``).

For a reference that holds attitude alone (a flight controller's, docs/design.md 9.1) or that
stays still, where a position alignment has nothing to fit. Each estimate is associated with the
reference by time (``association.py``) and nothing is aligned; per matched pair, in W (ENU) and B
(FLU) as the trajectories are:

* roll, pitch, yaw errors: the differences of the ZYX angles (``R_WB = Rz(yaw) Ry(pitch)
  Rx(roll)``, ``geometry.rots_to_rpy``), estimate minus reference, wrapped to [-180, 180) deg;
* the rotation angle ``|Log(R_ref^T R_est)|`` [deg].

``remove_yaw_offset``: a constant yaw offset, the circular mean ``atan2(mean sin, mean cos)`` of
the yaw errors, is taken out first (the estimate turned by ``Rz(-offset)`` about W's z, which
changes its yaw alone) and reported: the part a declination or a magnetic north that is not the
reference's explains. Statistics: ``rmse``, ``mean`` (signed) and ``max`` (of the absolute value).
Near pitch +-90 deg roll and yaw are ill-defined; the rotation angle stays meaningful.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import quats_to_rots, rots_to_rpy, wrap_angle
from ..io.trajectory import Trajectory
from .association import associate_trajectories
from .trajectory import as_trajectory, load_trajectory


def _stats_deg(err_rad: np.ndarray) -> dict:
    e = np.degrees(np.asarray(err_rad, dtype=float))
    return {"rmse": float(np.sqrt(np.mean(e**2))), "mean": float(np.mean(e)), "max": float(np.max(np.abs(e)))}


def circular_mean(angles_rad: np.ndarray) -> float:
    """``atan2(mean sin, mean cos)`` [rad]; a yaw offset near +-180 deg averages correctly."""
    a = np.asarray(angles_rad, dtype=float)
    return float(np.arctan2(np.mean(np.sin(a)), np.mean(np.cos(a))))


def attitude_errors(est: Trajectory, ref: Trajectory, remove_yaw_offset: bool = False) -> dict:
    """Errors of associated (equal-length) trajectories: ``roll_deg``, ``pitch_deg``, ``yaw_deg``,
    ``rotation_deg`` statistics and ``yaw_offset_deg`` (None unless removed)."""
    if len(est) != len(ref):
        raise InputError(f"attitude_errors: {len(est)} estimated and {len(ref)} reference poses; associate them first")
    R_e, R_r = quats_to_rots(est.q_wxyz), quats_to_rots(ref.q_wxyz)
    d = wrap_angle(rots_to_rpy(R_e) - rots_to_rpy(R_r))
    offset = circular_mean(d[:, 2]) if remove_yaw_offset else 0.0
    if remove_yaw_offset:
        c, s = np.cos(-offset), np.sin(-offset)
        R_e = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ R_e
        d[:, 2] = wrap_angle(d[:, 2] - offset)
    R_err = np.einsum("nji,njk->nik", R_r, R_e)
    cos_angle = np.clip((np.trace(R_err, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    return {"roll_deg": _stats_deg(d[:, 0]), "pitch_deg": _stats_deg(d[:, 1]), "yaw_deg": _stats_deg(d[:, 2]),
            "rotation_deg": _stats_deg(np.arccos(cos_angle)),
            "yaw_offset_deg": float(np.degrees(offset)) if remove_yaw_offset else None}


def _load(item: Any) -> tuple[Trajectory, str | None]:
    if isinstance(item, (str, Path)):
        return load_trajectory(item), Path(item).stem
    return as_trajectory(item), None


def compare_attitude(est_paths_or_trajs: list[Any], ref: Any, labels: list[str] | None = None,
                     max_gap_s: float = 0.01, offset_s: float = 0.0, remove_yaw_offset: bool = False) -> dict:
    """One JSON-ready table ``{"mode", "max_gap_s", "offset_s", "remove_yaw_offset", "rows"}``;
    each row: ``label``, ``n_poses``, ``n_matched``, ``span_s`` (of the matched stamps) and
    :func:`attitude_errors`. Paths are read by ``load_trajectory`` (any format)."""
    if not est_paths_or_trajs:
        raise InputError("compare_attitude: no estimate given")
    if labels is not None and len(labels) != len(est_paths_or_trajs):
        raise InputError(f"compare_attitude: {len(labels)} labels for {len(est_paths_or_trajs)} estimates")
    ref_traj, _ = _load(ref)
    rows = []
    for k, item in enumerate(est_paths_or_trajs):
        est, stem = _load(item)
        label = labels[k] if labels is not None else (stem or f"estimate {k + 1}")
        est_a, ref_a = associate_trajectories(est, ref_traj, max_gap_s, offset_s)
        rows.append({"label": label, "n_poses": len(est), "n_matched": len(est_a),
                     "span_s": float(est_a.t_s[-1] - est_a.t_s[0]),
                     **attitude_errors(est_a, ref_a, remove_yaw_offset)})
    return {"mode": "attitude-only", "max_gap_s": max_gap_s, "offset_s": offset_s,
            "remove_yaw_offset": remove_yaw_offset, "rows": rows}


def format_attitude(result: dict) -> str:
    """Text form of :func:`compare_attitude`: one line per estimate, deg."""
    offset = "removed (estimate minus reference, circular mean)" if result["remove_yaw_offset"] else "not removed"
    head = f"{'label':<28}{'matched':>8}{'yaw off':>9}" + "".join(
        f"{name + ' rmse':>13}{'mean':>7}{'max':>7}" for name in ("roll", "pitch", "yaw", "rot"))
    lines = [f"attitude only (no alignment), association within {result['max_gap_s']:g} s; constant yaw offset "
             f"{offset}", head, "-" * len(head)]
    for row in result["rows"]:
        off = "-" if row["yaw_offset_deg"] is None else f"{row['yaw_offset_deg']:.3f}"
        cells = "".join(f"{row[k]['rmse']:>13.3f}{row[k]['mean']:>7.3f}{row[k]['max']:>7.3f}"
                        for k in ("roll_deg", "pitch_deg", "yaw_deg", "rotation_deg"))
        lines.append(f"{row['label'][:27]:<28}{row['n_matched']:>8d}{off:>9}{cells}")
    lines += ["", "Angles in deg: ZYX roll, pitch, yaw of R_WB, estimate minus reference; rot = |Log(R_ref^T R_est)|."]
    return "\n".join(lines)


__all__ = ["attitude_errors", "circular_mean", "compare_attitude", "format_attitude"]
