"""Scores of a run against the truth, as the paper's Table 2 gives them (fused, VO alone, INS alone),
for ``uavpose demo`` (a simulation, its truth in W) and ``uavpose run`` (a recording, its truth
moved into W first: :func:`truth_in_world`); the filter's consistency at the truth (NEES, NIS), and
the mean of the scores over seeds."""

from __future__ import annotations

import logging

import numpy as np

from ..dataset import Dataset, Truth
from ..errors import InputError
from ..eval.alignment import align
from ..eval.association import associate_trajectories
from ..eval.consistency import consistency_over_runs, nees, nees_summary, nis_summary, state_error_vector
from ..eval.metrics import ate
from ..eval.table2 import AXES, STATS, table2_blocks
from ..eval.trajectory import Trajectory
from ..filter.eskf import NominalState
from ..geometry import quat_to_rot, quats_to_rots, rots_to_quats
from ..io.truth import interpolate_poses
from ..pipeline import RunResult
from .summary import time_offset_summary


log = logging.getLogger(__name__)

def result_trajectory(res: RunResult) -> Trajectory:
    return Trajectory(res.t_s, res.p_WB, res.q_WB)


def truth_trajectory(truth: Truth) -> Trajectory:
    return Trajectory(truth.t_s, truth.p_WB, truth.q_WB)


def table2_scores(res: RunResult, truth_W: Trajectory) -> dict:
    """Table 2 blocks of fused, INS alone and VO alone (its poses from the filter's first output
    on, when it has any) against the truth in W, over the same span (after alignment)."""
    out: dict = {"fused": table2_blocks(result_trajectory(res), truth_W)}
    ins = res.ins_alone
    out["ins"] = table2_blocks(Trajectory(ins["t_s"], ins["p_WB"], ins["q_WB"]), truth_W)
    if res.vo_world is not None:
        vo = res.vo_world
        keep = vo["t_s"] >= res.t_s[0]
        if keep.any():
            try:  # a VO whose stamps match none of the truth's (a truth at the camera's times, shifted): no row
                out["vo"] = table2_blocks(Trajectory(vo["t_s"][keep], vo["p_WB"][keep], vo["q_WB"][keep]), truth_W)
            except InputError as e:
                log.warning("Table 2: no VO-alone row (%s)", e)
    return out


def _yaw_about_z(R: np.ndarray) -> float:
    """Angle of the rotation about z closest to ``R`` (Frobenius)."""
    return float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))


def truth_in_world(truth: Truth, res: RunResult) -> Trajectory:
    """A recording's truth moved into W at the filter's first output (:mod:`uavpose.app.run`)."""
    p_G, R_G = interpolate_poses(truth, res.t_s[:1])
    yaw = _yaw_about_z(quat_to_rot(res.q_WB[0]) @ R_G[0].T)
    c, s = np.cos(yaw), np.sin(yaw)
    R_WG = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    t_WG = res.p_WB[0] - R_WG @ p_G[0]
    R_WB = np.einsum("ij,njk->nik", R_WG, quats_to_rots(truth.q_WB))
    return Trajectory(truth.t_s, truth.p_WB @ R_WG.T + t_WG, rots_to_quats(R_WB))


FIRST_S = 20.0  # the first seconds of the output, scored on their own too [s]


def recording_scores(truth_W: Trajectory, truth: Truth, res: RunResult) -> dict:
    """A recording's scores: Table 2 blocks against the truth in W, and the SE(3)-aligned ATE."""
    fused = result_trajectory(res)
    out: dict = {"table2": table2_scores(res, truth_W)}
    est_a, gt_a = associate_trajectories(fused, truth_trajectory(truth), max_gap_s=0.01)
    a = ate(align(est_a, gt_a, "se3")[0], gt_a)
    out["ate_se3_rmse_m"] = a["trans"]["rmse"]
    out["ate_se3"] = a
    first = np.flatnonzero(est_a.t_s < est_a.t_s[0] + FIRST_S)  # the start alone, aligned on its own
    if len(first) >= 3:
        e, g = est_a.subset(first), gt_a.subset(first)
        out[f"ate_se3_rmse_m_first_{FIRST_S:.0f}s"] = ate(align(e, g, "se3")[0], g)["trans"]["rmse"]
    out["ate_associated_poses"] = len(est_a)
    out["truth_frame"] = "truth moved into W by position and yaw at the filter's first output (uavpose.app.run docstring)"
    return out


def simulation_scores(ds: Dataset, res: RunResult) -> dict:
    """A simulated run's scores (its truth is in W): Table 2 blocks, the scale against the
    simulator's, the output rate, the update and stream counts, and :func:`run_consistency`."""
    out = table2_scores(res, truth_trajectory(ds.truth))
    sc = res.scale
    lam, sig = sc.value_or_wls
    out["scale"] = {"estimate": float(lam), "truth": ds.meta.get("scale_truth"), "sigma": float(sig), "pairs": sc.n_used,
                    "accepted": sc.accepted, "accepted_wide": sc.accepted_wide}
    dt = np.diff(res.t_s)
    out["rate_hz"] = float(1.0 / np.mean(dt)) if len(dt) else 0.0
    out["fusing_since_s"] = sc.fusing_since_s
    out["updates"] = {k: dict(v) for k, v in res.update_counts.items()}
    t_d = time_offset_summary(res)
    out["time_offset"] = {"estimate_s": t_d["estimate_s"], "sigma_s": t_d["sigma_s"],
                          "truth_s": float(ds.meta.get("vo_time_offset_s", 0.0))}
    out["consistency"] = run_consistency(res, ds.truth)
    out["streams"] = {k: vars(v) for k, v in res.counts.items()}
    return out


def run_consistency(res: RunResult, truth: Truth) -> dict:
    """Pose and full-state NEES at the ~1 Hz snapshots once fusing, and NIS per update type; also
    the accepted NIS per type over time (``nis_series``, for :func:`consistency_over_runs`; not
    written: innovations.csv has it). ``truth`` on the snapshots' instants, with v and biases."""
    t_from = res.scale.fusing_since_s
    errs, covs, times = [], [], []
    for t, x, P in res.snapshots:
        i = int(np.searchsorted(truth.t_s, t))
        if t_from is None or t < t_from or i >= len(truth.t_s) or abs(truth.t_s[i] - t) > 1e-6:
            continue
        xs = NominalState.from_vector(x)
        est = {k: getattr(xs, k)[None] for k in ("p_WB", "q_WB", "v_WB", "b_a", "b_g")}
        true = {k: getattr(truth, k)[i:i + 1] for k in ("p_WB", "q_WB", "v_WB", "b_a", "b_g")}
        errs.append(state_error_vector(est, true)[0])
        covs.append(P)
        times.append(float(t))
    recs = [r for r in res.innovations if t_from is not None and r.t_s >= t_from]
    out: dict = {"nis": nis_summary(recs, gate_probability=res.config.filter.gate_probability)}
    series: dict = {}
    for r in recs:
        if r.accepted:
            s = series.setdefault(r.kind, {"t_s": [], "values": []})
            s["t_s"].append(float(r.t_s))
            s["values"].append(float(r.nis))
    out["nis_series"] = series
    if errs:
        e, P = np.array(errs), np.array(covs)
        for key, v, dof in (("pose_nees", nees(e[:, :6], P[:, :6, :6]), 6), ("state_nees", nees(e, P), 15)):
            out[key] = nees_summary(v, dof) | {"t_s": times, "values": v.tolist()}
    return out


def for_json(m: dict) -> dict:
    """Scores ``m`` without what is only kept for the mean over seeds (the NIS series)."""
    out = dict(m)
    if "consistency" in out:
        out["consistency"] = {k: v for k, v in out["consistency"].items() if k != "nis_series"}
    return out


def mean_scores(per_seed: list[dict], gate_probability: float | None = None) -> dict:
    """Mean over seeds of every Table 2 cell and of the scale, and the consistency over them
    (``gate_probability``: the filter's chi-square gate, for the accepted NIS's interval)."""
    mean: dict = {}
    for method in ("fused", "vo", "ins"):
        if all(method in m for m in per_seed):
            mean[method] = {ax: {s: float(np.mean([m[method][ax][s] for m in per_seed])) for s in STATS} for ax in AXES}
    mean["scale"] = {
        "estimate": float(np.mean([m["scale"]["estimate"] for m in per_seed])),
        "truth": per_seed[0]["scale"]["truth"],
        "sigma": float(np.mean([m["scale"]["sigma"] for m in per_seed])),
        "not_accepted": sum(not m["scale"].get("accepted", True) for m in per_seed),  # seeds
        "accepted_wide": sum(bool(m["scale"].get("accepted_wide")) for m in per_seed),  # seeds
    }
    mean["rate_hz"] = float(np.mean([m["rate_hz"] for m in per_seed]))
    if all("consistency" in m for m in per_seed):
        mean["consistency"] = consistency_over_runs([m["consistency"] for m in per_seed], gate_probability=gate_probability)
    if all("vo_frontend" in m for m in per_seed):
        mean["vo_frontend"] = {k: float(np.mean([m["vo_frontend"][k] for m in per_seed]))
                               for k in ("ate_sim3_m", "path_m", "ate_percent", "fps")
                               if all(m["vo_frontend"].get(k) is not None for m in per_seed)}
    return mean


__all__ = ["for_json", "mean_scores", "recording_scores", "result_trajectory", "run_consistency", "simulation_scores",
           "table2_scores", "truth_in_world", "truth_trajectory"]
