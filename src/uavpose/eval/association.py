"""Timestamp association of an estimate with ground truth (docs/design.md section 10, eval).

Nearest neighbour within ``max_gap_s``, as evo's ``sync.associate_trajectories`` (evo 1.38):
the shorter sequence is walked, each of its stamps is matched to the closest stamp of the longer
one (ties go to the earlier stamp), and pairs further apart than ``max_gap_s`` are dropped. A
stamp of the longer sequence may be matched more than once, as in evo.

``offset_s`` is added to the estimate's stamps before matching (``t_gt ~ t_est + offset_s``, evo's
``--t_offset``); the returned trajectories keep their own stamps.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..io.trajectory import Trajectory
from .trajectory import as_trajectory


def _nearest(short: np.ndarray, long: np.ndarray, max_gap_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices (into short, into long) of nearest matches within ``max_gap_s``; evo's tie rule."""
    inside = (short >= long[0] - max_gap_s) & (short <= long[-1] + max_gap_s)
    i_short = np.flatnonzero(inside)
    s = short[i_short]
    upper = np.minimum(np.searchsorted(long, s, side="right"), len(long) - 1)
    diff_ub = long[upper] - s
    diff_lb = np.where(upper > 0, s - long[np.maximum(upper - 1, 0)], np.inf)
    take_ub = (diff_ub <= max_gap_s) & (diff_ub < diff_lb)
    take_lb = ~take_ub & (diff_lb <= max_gap_s) & (diff_lb <= diff_ub)
    keep = take_ub | take_lb
    i_long = np.where(take_ub, upper, upper - 1)
    return i_short[keep], i_long[keep]


def associate(
    t_est_s: np.ndarray, t_gt_s: np.ndarray, max_gap_s: float = 0.01, offset_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i_est, i_gt)`` of associated stamps, both (M,) int, in walking order.

    Both stamp arrays must be non-decreasing. Raises :class:`InputError` when nothing matches.
    """
    t_est = np.asarray(t_est_s, dtype=float)
    t_gt = np.asarray(t_gt_s, dtype=float)
    if max_gap_s < 0:
        raise InputError(f"associate: max_gap_s must be >= 0, got {max_gap_s}")
    for name, t in (("estimate", t_est), ("ground truth", t_gt)):
        if t.ndim != 1 or len(t) == 0:
            raise InputError(f"associate: {name} stamps must be a non-empty 1-D array, got shape {t.shape}")
        if (np.diff(t) < 0).any():
            raise InputError(f"associate: {name} stamps are not sorted")
    if len(t_gt) >= len(t_est):  # evo walks the estimate unless the truth is shorter
        i_est, i_gt = _nearest(t_est, t_gt + (-offset_s), max_gap_s)
    else:
        i_gt, i_est = _nearest(t_gt, t_est + offset_s, max_gap_s)
    if len(i_est) == 0:
        raise InputError(
            f"associate: no matching stamps within max_gap_s={max_gap_s} s (offset {offset_s} s)"
        )
    return i_est, i_gt


def associate_trajectories(
    est: Trajectory, gt: Trajectory, max_gap_s: float = 0.01, offset_s: float = 0.0
) -> tuple[Trajectory, Trajectory]:
    """New trajectories ``(est_sub, gt_sub)`` of equal length with associated poses."""
    est, gt = as_trajectory(est), as_trajectory(gt)
    i_est, i_gt = associate(est.t_s, gt.t_s, max_gap_s, offset_s)
    return est.subset(i_est), gt.subset(i_gt)
