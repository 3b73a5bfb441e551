"""The paper's Table 2: per-axis position and attitude errors, and a formatter beside its numbers.

Errors are ``est − gt`` on associated samples *without alignment* (both trajectories are already
in W): x, y, z [m]; roll, pitch, yaw [deg] as ZYX Euler angles (``geometry.rots_to_rpy``), the
angle differences wrapped to [−180°, 180°). Per axis: ``max`` = max |error|, ``std`` = standard
deviation of the error (population, ddof=0), ``rmse``.

The paper's own numbers are in :data:`PAPER_TABLE2`. Its attitude "Std" values (0.014–0.025)
cannot be degrees next to RMSEs near 2°: they are likely radians (docs/design.md 11.9); they are kept
as printed, and :func:`format_table2` marks them with a footnote.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from ..geometry import rots_to_rpy, wrap_angle
from ..io.trajectory import Trajectory
from .association import associate_trajectories

AXES = ("x", "y", "z", "roll", "pitch", "yaw")
TABLE_AXES = ("x", "y", "roll", "pitch", "yaw")  # the paper's columns
STATS = ("max", "std", "rmse")


def _blocks(**cols: tuple[float | None, float | None, float | None]) -> dict[str, dict[str, float]]:
    return {ax: {k: v for k, v in zip(STATS, vals) if v is not None} for ax, vals in cols.items()}


PAPER_TABLE2: dict[str, dict[str, dict[str, float]]] = {
    "fused": _blocks(
        x=(0.941, 0.312, 0.495),
        y=(1.871, 0.401, 0.995),
        roll=(5.157, 0.014, 1.915),
        pitch=(3.839, 0.021, 1.878),
        yaw=(5.500, 0.025, 2.235),
    ),
    "ORB-SLAM": _blocks(
        x=(None, None, 0.473), y=(None, None, 1.167),
        roll=(None, None, 2.943), pitch=(None, None, 3.799), yaw=(None, None, 3.384),
    ),
    "INS": _blocks(
        x=(None, None, 947.4), y=(None, None, 411.6),
        roll=(None, None, 2.454), pitch=(None, None, 1.823), yaw=(None, None, 3.349),
    ),
}
"""The paper's Table 2 as printed: ``{method: {axis: {"max"|"std"|"rmse": value}}}``, m and deg."""

PAPER_FOOTNOTE = (
    "† paper's attitude Std as printed (0.014-0.025): likely radians, not degrees (docs/design.md 11.9)"
)


def axis_errors(est: Trajectory, gt: Trajectory) -> dict[str, np.ndarray]:
    """Per-axis errors ``est − gt`` of two associated trajectories: m for x, y, z; deg for r, p, y."""
    if len(est) != len(gt) or len(est) == 0:
        raise InputError(f"table2: trajectories must be associated first ({len(est)} vs {len(gt)} poses)")
    dp = est.p - gt.p
    datt = np.degrees(wrap_angle(rots_to_rpy(est.rotations()) - rots_to_rpy(gt.rotations())))
    cols = np.column_stack([dp, datt])
    return {ax: cols[:, k] for k, ax in enumerate(AXES)}


def paired_blocks(est: Trajectory, gt: Trajectory) -> dict[str, dict[str, float]]:
    """Table 2 blocks of two trajectories already associated pose by pose (equal length)."""
    out = {}
    for ax, e in axis_errors(est, gt).items():
        out[ax] = {
            "max": float(np.max(np.abs(e))),
            "std": float(np.std(e)),
            "rmse": float(np.sqrt(np.mean(e**2))),
        }
    return out


def table2_blocks(est: Trajectory, gt: Trajectory, max_gap_s: float = 0.01) -> dict[str, dict[str, float]]:
    """``{"x": {"max", "std", "rmse"}, ..., "yaw": {...}}`` on samples associated within max_gap_s."""
    return paired_blocks(*associate_trajectories(est, gt, max_gap_s))


def _cell(blocks: dict, ax: str, stat: str, mark: str = "") -> str:
    v = blocks.get(ax, {}).get(stat)
    if v is None:
        return f"{'-':>9}"
    return f"{v:>8.3f}{mark or ' '}" if abs(v) < 1000 else f"{v:>8.1f}{mark or ' '}"


def _row_lines(label: str, blocks: dict, paper: bool) -> list[str]:
    lines = []
    stats = [s for s in STATS if any(s in blocks.get(ax, {}) for ax in TABLE_AXES)]
    for k, stat in enumerate(stats):
        name = label if k == 0 else ""
        cells = []
        for ax in TABLE_AXES:
            mark = "†" if paper and label.endswith("fused") and stat == "std" and ax in ("roll", "pitch", "yaw") else ""
            cells.append(_cell(blocks, ax, stat, mark))
        lines.append(f"{name:<22}{stat.capitalize() if stat != 'rmse' else 'RMSE':<6}" + "".join(cells))
    return lines


def _key(label: str) -> str:
    return "".join(ch for ch in label.lower() if ch.isalnum())


def format_table2(
    rows: dict[str, dict[str, dict[str, float]]], paper: dict | None = PAPER_TABLE2
) -> str:
    """Text table in the paper's Table 2 layout: our rows, each followed by the paper's row of the
    same method (matched ignoring case and punctuation), then the paper's remaining rows."""
    header = f"{'method':<22}{'':<6}" + "".join(f"{h:>9}" for h in ("x (m)", "y (m)", "roll(°)", "pitch(°)", "yaw(°)"))
    lines = [header, "-" * len(header)]
    paper = dict(paper or {})
    by_key = {_key(k): k for k in paper}
    for label, blocks in rows.items():
        lines += _row_lines(label, blocks, paper=False)
        match = by_key.pop(_key(label), None)
        if match is not None:
            lines += _row_lines(f"paper: {match}", paper.pop(match), paper=True)
    for name in list(paper):
        lines += _row_lines(f"paper: {name}", paper[name], paper=True)
    if any("†" in ln for ln in lines):
        lines.append(PAPER_FOOTNOTE)
    return "\n".join(lines)
