"""Trajectory error metrics: ATE, RPE (evo style) and RPE over path-length segments (KITTI/rpg).

All functions take *associated* trajectories of equal length (``association.py``), already
aligned where that is wanted (``alignment.py``), and return plain dicts of floats (JSON-ready).
Definitions follow evo 1.38 so that numbers agree with it (tests/eval compare to 1e-6 m):

- ATE: ``|p_est,i - p_gt,i|`` (evo APE translation part) and the angle of ``R_est,iᵀ R_gt,i``
  (evo APE rotation_angle_deg).
- RPE: for index pairs (i, j), ``E = (Q_i⁻¹ Q_j)⁻¹ (P_i⁻¹ P_j)`` with Q truth and P estimate;
  translation ``|t(E)|`` [m] and rotation angle ``|Log R(E)|`` [deg]. Pairs by a delta in frames,
  metres of travelled path (both as evo's ``id_pairs_from_delta``, pairs taken from the estimate by
  default) or seconds (evo has no time delta; same rule with elapsed time in place of path).
- Segments: pairs (i, j) whose *ground-truth* path length is closest to L (within ``rel_tol``·L),
  every pose a start, errors also per metre of that segment as KITTI (``%`` and ``deg/m``).

Statistics are evo's: rmse, mean, median, std (population, ddof=0), min, max, sse, n.
The paper's Table 2 (per-axis errors without alignment) lives in ``table2.py`` and is re-exported.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..io.trajectory import Trajectory
from .table2 import PAPER_TABLE2, format_table2, table2_blocks
from .trajectory import as_trajectory, path_lengths

__all__ = [
    "PAPER_TABLE2",
    "ate",
    "error_stats",
    "format_table2",
    "relative_pairs",
    "rpe",
    "rpe_segments",
    "table2_blocks",
]

UNITS = ("frames", "m", "s")


def error_stats(e: np.ndarray) -> dict[str, float]:
    """evo's statistics of an error array: rmse, mean, median, std, min, max, sse, n."""
    e = np.asarray(e, dtype=float)
    if e.size == 0:
        raise InputError("error_stats: no error samples")
    return {
        "rmse": float(np.sqrt(np.mean(e**2))),
        "mean": float(np.mean(e)),
        "median": float(np.median(e)),
        "std": float(np.std(e)),
        "min": float(np.min(e)),
        "max": float(np.max(e)),
        "sse": float(np.sum(e**2)),
        "n": int(e.size),
    }


def _rotation_angles(r: np.ndarray) -> np.ndarray:
    """Angle [rad] of each rotation in (N, 3, 3), stable near 0 and pi."""
    sin_half2 = np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1)
    cos_part = np.trace(r, axis1=1, axis2=2) - 1.0
    return np.arctan2(np.linalg.norm(sin_half2, axis=1), cos_part)


def _check_pair(est: Trajectory, gt: Trajectory) -> tuple[Trajectory, Trajectory]:
    est, gt = as_trajectory(est), as_trajectory(gt)
    if len(est) != len(gt) or len(est) == 0:
        raise InputError(f"metrics: trajectories must be associated first ({len(est)} vs {len(gt)} poses)")
    return est, gt


def ate(est: Trajectory, gt: Trajectory) -> dict[str, dict[str, float]]:
    """Absolute trajectory error: ``{"trans": stats [m], "rot_deg": stats [deg]}``."""
    est, gt = _check_pair(est, gt)
    trans = np.linalg.norm(est.p - gt.p, axis=1)
    r_err = np.einsum("nji,njk->nik", est.rotations(), gt.rotations())
    return {"trans": error_stats(trans), "rot_deg": error_stats(np.degrees(_rotation_angles(r_err)))}


# ---------------------------------------------------------------- pairs


def _consecutive(increments: np.ndarray, delta: float) -> list[int]:
    """evo's consecutive rule: a new id whenever the accumulated increment reaches ``delta``."""
    ids, acc = [0], 0.0
    for i, step in enumerate(increments, start=1):
        acc += float(step)
        if acc >= delta:
            ids.append(i)
            acc = 0.0
    return ids


def _closest_after(values: np.ndarray, delta: float, tol: float) -> np.ndarray:
    """For each i, the first j > i whose ``values[j] - values[i]`` is closest to ``delta``
    (evo's all-pairs rule; ``values`` non-decreasing); pairs off by more than ``tol`` dropped."""
    n = len(values)
    i = np.arange(n - 1)
    target = values[i] + delta
    hi = np.clip(np.searchsorted(values, target, side="left"), i + 1, n - 1)
    lo = np.maximum(hi - 1, i + 1)
    lo = np.maximum(np.searchsorted(values, values[lo], side="left"), i + 1)  # first of equal values
    err_hi = np.abs(values[hi] - values[i] - delta)
    err_lo = np.abs(values[lo] - values[i] - delta)
    j = np.where(err_lo <= err_hi, lo, hi)
    err = np.minimum(err_lo, err_hi)
    keep = err <= tol
    return np.column_stack([i[keep], j[keep]])


def relative_pairs(
    traj: Trajectory, delta: float, unit: str = "frames", all_pairs: bool = False, rel_tol: float = 0.1
) -> np.ndarray:
    """Index pairs (M, 2) separated by ``delta`` frames, metres of path or seconds (module doc)."""
    traj = as_trajectory(traj)
    if unit not in UNITS:
        raise InputError(f"rpe: unknown delta unit {unit!r}, expected one of {', '.join(UNITS)}")
    if not delta > 0:
        raise InputError(f"rpe: delta must be > 0, got {delta}")
    n = len(traj)
    if unit == "frames":
        if float(delta) != int(delta):
            raise InputError(f"rpe: a delta in frames must be an integer, got {delta}")
        d = int(delta)
        start = np.arange(0, n - d) if all_pairs else np.arange(0, n, d)[:-1]
        pairs = np.column_stack([start, start + d]) if len(start) else np.zeros((0, 2), int)
    else:
        values = path_lengths(traj.p) if unit == "m" else traj.t_s - traj.t_s[0]
        if all_pairs:
            pairs = _closest_after(values, float(delta), float(delta) * rel_tol)
        else:
            steps = np.linalg.norm(np.diff(traj.p, axis=0), axis=1) if unit == "m" else np.diff(traj.t_s)
            ids = _consecutive(steps, float(delta))
            pairs = np.column_stack([ids[:-1], ids[1:]]) if len(ids) > 1 else np.zeros((0, 2), int)
    if len(pairs) == 0:
        raise InputError(f"rpe: delta = {delta} {unit} gives no pairs among {n} poses")
    return pairs.astype(int)


def relative_errors(est: Trajectory, gt: Trajectory, pairs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Translation [m] and rotation angle [rad] of ``E = (Q_i⁻¹Q_j)⁻¹ (P_i⁻¹P_j)`` for each pair."""
    est, gt = _check_pair(est, gt)
    i, j = pairs[:, 0], pairs[:, 1]

    def rel(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
        r = traj.rotations()
        r_rel = np.einsum("nki,nkj->nij", r[i], r[j])
        t_rel = np.einsum("nki,nk->ni", r[i], traj.p[j] - traj.p[i])
        return r_rel, t_rel

    r_q, t_q = rel(gt)
    r_p, t_p = rel(est)
    t_e = np.einsum("nki,nk->ni", r_q, t_p - t_q)
    r_e = np.einsum("nki,nkj->nij", r_q, r_p)
    return np.linalg.norm(t_e, axis=1), _rotation_angles(r_e)


def rpe(
    est: Trajectory,
    gt: Trajectory,
    delta: float = 1,
    unit: str = "frames",
    all_pairs: bool = False,
    rel_tol: float = 0.1,
    pairs_from: str = "est",
) -> dict:
    """Relative pose error as evo's RPE: ``{"trans": stats [m], "rot_deg": stats, ...}``."""
    est, gt = _check_pair(est, gt)
    if pairs_from not in ("est", "gt"):
        raise InputError(f"rpe: pairs_from must be 'est' or 'gt', got {pairs_from!r}")
    pairs = relative_pairs(est if pairs_from == "est" else gt, delta, unit, all_pairs, rel_tol)
    trans, rot = relative_errors(est, gt, pairs)
    return {
        "delta": float(delta),
        "unit": unit,
        "all_pairs": bool(all_pairs),
        "n_pairs": int(len(pairs)),
        "trans": error_stats(trans),
        "rot_deg": error_stats(np.degrees(rot)),
    }


def rpe_segments(
    est: Trajectory,
    gt: Trajectory,
    lengths_m: list[float] | None = None,
    fractions: tuple[float, ...] = (0.1, 0.2, 0.3, 0.4, 0.5),
    rel_tol: float = 0.1,
) -> list[dict]:
    """RPE over ground-truth path segments (rpg/KITTI); lengths default to ``fractions`` of the path.

    One dict per length with ``length_m``, ``n_pairs`` and stats of ``trans`` [m], ``trans_pct``
    [% of the segment's truth path], ``rot_deg`` [deg] and ``rot_deg_per_m``; a length with no
    segment has ``n_pairs`` 0.
    """
    est, gt = _check_pair(est, gt)
    dist = path_lengths(gt.p)
    if lengths_m is None:
        lengths_m = [float(f) * float(dist[-1]) for f in fractions]
    out = []
    for length in lengths_m:
        if not length > 0:
            raise InputError(f"rpe_segments: segment length must be > 0, got {length}")
        pairs = _closest_after(dist, float(length), float(length) * rel_tol) if len(gt) > 1 else np.zeros((0, 2))
        row: dict = {"length_m": float(length), "n_pairs": int(len(pairs))}
        if len(pairs):
            pairs = pairs.astype(int)
            trans, rot = relative_errors(est, gt, pairs)
            rot_deg = np.degrees(rot)
            seg_m = dist[pairs[:, 1]] - dist[pairs[:, 0]]  # each segment's own length, within rel_tol of L
            row |= {
                "trans": error_stats(trans),
                "trans_pct": error_stats(100.0 * trans / seg_m),
                "rot_deg": error_stats(rot_deg),
                "rot_deg_per_m": error_stats(rot_deg / seg_m),
            }
        out.append(row)
    return out
