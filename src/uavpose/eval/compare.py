"""Compare one or more estimates with ground truth: ATE, RPE and Table 2 blocks per estimate.

Used by ``uavpose eval EST [EST...] --gt GT [--align] [--labels] [--json]``. Each estimate is
associated with the truth (``association.py``), aligned by ``align`` (``alignment.py``), and then
measured: ATE and RPE as evo (``metrics.py``), and the paper's Table 2 blocks (``table2.py``) of
the *aligned* estimate (with ``align="none"`` these are the raw errors in W, as the paper's).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..geometry import quats_mul, quats_to_rots, rot_to_quat
from ..io.trajectory import Trajectory
from .alignment import align as align_fn
from .association import associate_trajectories
from .metrics import ate, rpe
from .table2 import format_table2, paired_blocks
from .trajectory import as_trajectory, load_trajectory


def _load(item: Any) -> tuple[Trajectory, str | None]:
    if isinstance(item, (str, Path)):
        return load_trajectory(item), Path(item).stem
    return as_trajectory(item), None


def camera_trajectory(body: Trajectory, T_BC: np.ndarray) -> Trajectory:
    """The camera's poses ``T_WC = T_WB T_BC`` from body poses (``T_BC``: the camera in the body)."""
    T_BC = np.asarray(T_BC, dtype=float)
    if T_BC.shape != (4, 4) or not np.isfinite(T_BC).all():
        raise InputError(f"T_BC: expected a finite 4x4 matrix, got shape {T_BC.shape}")
    p = body.p + np.einsum("nij,j->ni", quats_to_rots(body.q_wxyz), T_BC[:3, 3])
    q = quats_mul(body.q_wxyz, np.broadcast_to(rot_to_quat(T_BC[:3, :3]), body.q_wxyz.shape))
    return Trajectory(body.t_s, p, q)


def compare(
    est_paths_or_trajs: list[Any],
    gt: Any,
    align: str = "se3",
    labels: list[str] | None = None,
    max_gap_s: float = 0.01,
    offset_s: float = 0.0,
    rpe_delta: float = 1.0,
    rpe_unit: str = "s",
    T_BC: np.ndarray | None = None,
) -> dict:
    """One JSON-ready table: ``{"align", "max_gap_s", "rpe_delta", "rpe_unit", "rows": [...]}``.

    ``T_BC`` (the camera in the body): the estimates are camera poses (a VO's or SLAM's output)
    and the ground truth, body poses, is moved to the camera first (:func:`camera_trajectory`),
    so both sides are the camera's; exact in metres whatever the estimate's scale, which the
    alignment (``sim3``) then finds. Errors are then the camera's, in its frame.

    Each row: ``label``, ``n_poses``, ``n_matched``, ``alignment`` (R, t, s), ``ate`` (trans [m],
    rot_deg), ``rpe`` (trans [m], rot_deg; pairs ``rpe_delta`` ``rpe_unit`` apart, from the
    estimate, consecutive), ``table2`` blocks. Paths are read by ``load_trajectory`` (any format).
    """
    if not est_paths_or_trajs:
        raise InputError("compare: no estimate given")
    if labels is not None and len(labels) != len(est_paths_or_trajs):
        raise InputError(f"compare: {len(labels)} labels for {len(est_paths_or_trajs)} estimates")
    gt_traj, _ = _load(gt)
    if T_BC is not None:
        gt_traj = camera_trajectory(gt_traj, T_BC)
    rows = []
    for k, item in enumerate(est_paths_or_trajs):
        est, stem = _load(item)
        label = labels[k] if labels is not None else (stem or f"estimate {k + 1}")
        est_a, gt_a = associate_trajectories(est, gt_traj, max_gap_s, offset_s)
        aligned, alignment = align_fn(est_a, gt_a, align)
        rows.append(
            {
                "label": label,
                "n_poses": len(est),
                "n_matched": len(est_a),
                "alignment": alignment.to_dict(),
                "ate": ate(aligned, gt_a),
                "rpe": rpe(aligned, gt_a, rpe_delta, rpe_unit),
                "table2": paired_blocks(aligned, gt_a),
            }
        )
    return {"align": align, "max_gap_s": max_gap_s, "rpe_delta": rpe_delta, "rpe_unit": rpe_unit,
            "frame": "body" if T_BC is None else "camera", "rows": rows}


def format_comparison(result: dict, paper: dict | None = None) -> str:
    """Text form of :func:`compare`'s result: a metrics table, then the Table 2 blocks."""
    rpe_head = f"RPE/{result['rpe_delta']:g}{result['rpe_unit']}"
    head = (
        f"{'label':<28}{'matched':>8}{'scale':>8}{'ATE rmse':>10}{'mean':>8}{'median':>8}{'max':>8}"
        f"{'rot rmse':>10}{rpe_head + ' m':>14}{'deg':>8}"
    )
    lines = [f"alignment: {result['align']}, association within {result['max_gap_s']:g} s", head, "-" * len(head)]
    for row in result["rows"]:
        a, r = row["ate"], row["rpe"]
        lines.append(
            f"{row['label'][:27]:<28}{row['n_matched']:>8d}{row['alignment']['s']:>8.4f}"
            f"{a['trans']['rmse']:>10.4f}{a['trans']['mean']:>8.4f}{a['trans']['median']:>8.4f}"
            f"{a['trans']['max']:>8.4f}{a['rot_deg']['rmse']:>10.3f}"
            f"{r['trans']['rmse']:>14.4f}{r['rot_deg']['rmse']:>8.3f}"
        )
    lines += ["", "ATE in m, rotations in deg.", "", "Table 2 blocks (per-axis errors after alignment):"]
    lines.append(format_table2({row["label"]: row["table2"] for row in result["rows"]}, paper=paper))
    return "\n".join(lines)
