"""The main job: simulate the paper's outdoor flight, run the pipeline, score it like the paper's
Table 2 (fused, VO alone, INS alone), and write the run folder. Library code: returns results,
never prints."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import Config, VisionConfig, dump_yaml
from ..dataset import Dataset
from ..eval.table2 import AXES, STATS, table2_blocks
from ..filter.eskf import NominalState
from ..eval.consistency import anees_over_runs, gated_chi2_bounds, nees, nees_summary, nis_summary, state_error_vector
from ..eval.report import write_report
from ..io.atomic import atomic_write_text
from ..io.output_folder import output_folder
from ..io.trajectory import Trajectory, write_tum
from ..pipeline import RunResult, run_pipeline
from .run_folder import write_innovations, write_scale, write_states
from ..sim.config import TRACK_LENGTH_M, RangeSimConfig, SimConfig
from ..sim.scenarios import default_config, simulate
from ..sim.frontend_loop import FrontendConfig, frontend_dataset, frontend_metrics


@dataclass(frozen=True)
class DemoConfig:
    """The resolved config of a demo run: the simulator's and the estimator's."""

    scenario: str = "paper-outdoor"
    sim: SimConfig = field(default_factory=lambda: default_config("paper-outdoor"))
    # The simulator's error statistics are known, so the demo's filter models them: the VO's
    # (vision.vo_error_model "markov", sized from VoSimConfig) and the sonar's 1 cm over the
    # simulated flat ground (RangeSimConfig). Real recordings default to "white" and 3 cm.
    estimator: Config = field(default_factory=lambda: Config(vision=VisionConfig(
        vo_error_model="markov", range_sigma_m=RangeSimConfig().noise_m)))
    vo_frontend: bool = False  # True: rendered frames through uavpose.vo replace the VO emulator
    frontend: FrontendConfig = field(default_factory=FrontendConfig)


# The filter's VO noise with the front end in the loop (uavpose.vo on rendered frames), from its
# accuracy measured on paper-outdoor seed 0: per frame (40 ms) 2.0 cm and 0.075 deg RMS of motion
# error; VO alone after Sim(3) alignment 0.10 m and 0.76 deg (ATE), mostly slow drift, not jitter.
# sigma_p = that ATE, sigma_theta = 1 deg (the attitude ATE rounded up). Pose NEES stays far above
# 6 with any white sigma (mean ~7700 here; ~340 with sigma_p = 1 m): the VO's error in W is
# dominated by biases (the 0.7 % error of the take-off scale, V's tilt), not white noise.
FRONTEND_SIGMA_P_M = 0.1
FRONTEND_SIGMA_THETA_RAD = float(np.radians(1.0))


def frontend_demo_config(scenario: str = "paper-outdoor") -> DemoConfig:
    """The demo with the VO front end in the loop and the filter's VO noise set for it.

    sigma_p / sigma_theta: the front end's own error on the rendered paper-outdoor flight, not the
    emulator's (the default VisionConfig is sized from the paper's ORB-SLAM row)."""
    est = Config()
    vision = dataclasses.replace(est.vision, sigma_p_m=FRONTEND_SIGMA_P_M, sigma_theta_rad=FRONTEND_SIGMA_THETA_RAD)
    # White VO model with in-flight refits of lambda (ScaleConfig.reestimate_in_flight): this VO's
    # error over the climb at 18-26 s is centimetres.
    return DemoConfig(scenario=scenario, sim=default_config(scenario),
                      estimator=dataclasses.replace(est, vision=vision), vo_frontend=True)


def map_demo_config(scenario: str = "paper-outdoor") -> DemoConfig:
    """The demo with the VO's errors as a VO's map carries them, and the filter told so: the
    matched model of the consistency check (issue 4). The slow error builds up in the map (sim
    ``slow_error_frame`` "map"; filter ``vo_slow_frame`` "map", the emulator's sizes, its
    5-15 mm white error); the along-track error is smooth, a Gauss-Markov process over
    ``TRACK_LENGTH_M`` of forward travel (sim ``pos_track_length_m``), a state of the filter
    (``vo_track_length_m``), not white noise along a direction the filter knows only to a degree."""
    sim = default_config(scenario)
    sim = dataclasses.replace(sim, vo=dataclasses.replace(sim.vo, slow_error_frame="map", pos_track_length_m=TRACK_LENGTH_M))
    est = DemoConfig().estimator
    vision = dataclasses.replace(est.vision, vo_slow_frame="map", vo_slow_sigma_C_m=sim.vo.pos_slow_map_C_m,
                                 vo_white_p_C_m=sim.vo.pos_white_C_m, vo_track_length_m=sim.vo.pos_track_length_m)
    return DemoConfig(scenario=scenario, sim=sim, estimator=dataclasses.replace(est, vision=vision))


def result_trajectory(res: RunResult) -> Trajectory:
    return Trajectory(res.t_s, res.p_WB, res.q_WB)


def score_run(ds: Dataset, res: RunResult) -> dict:
    """Table 2 blocks for fused, VO alone and INS alone over the same span (after alignment)."""
    truth = Trajectory(ds.truth.t_s, ds.truth.p_WB, ds.truth.q_WB)
    out: dict = {}
    out["fused"] = table2_blocks(result_trajectory(res), truth)
    ins = res.ins_alone
    out["ins"] = table2_blocks(Trajectory(ins["t_s"], ins["p_WB"], ins["q_WB"]), truth)
    if res.vo_world is not None:
        vo = res.vo_world
        keep = vo["t_s"] >= res.t_s[0]
        out["vo"] = table2_blocks(Trajectory(vo["t_s"][keep], vo["p_WB"][keep], vo["q_WB"][keep]), truth)
    est = res.estimator
    lam, sig = est.scale.estimate() if est.scale_value is None else (est.scale_value, est.scale_sigma)
    out["scale"] = {"estimate": float(lam), "truth": ds.meta.get("scale_truth"), "sigma": float(sig), "pairs": est.scale.n_used,
                    "accepted": est.scale_value is not None, "accepted_wide": est.scale_accepted_wide}
    dt = np.diff(res.t_s)
    out["rate_hz"] = float(1.0 / np.mean(dt)) if len(dt) else 0.0
    out["fusing_since_s"] = est.fusing_since_s
    out["updates"] = {k: vars(v) for k, v in est.kf.counts.items()}
    out["consistency"] = consistency(ds, res)
    out["streams"] = {k: vars(v) for k, v in est.counts.items()}
    return out


def consistency(ds: Dataset, res: RunResult) -> dict:
    """Pose and full-state NEES at the ~1 Hz snapshots once fusing, and NIS per update type."""
    tr = ds.truth
    t_from = res.estimator.fusing_since_s
    errs, covs, times = [], [], []
    for t, x, P in res.snapshots:
        i = int(np.searchsorted(tr.t_s, t))
        if t_from is None or t < t_from or i >= len(tr.t_s) or abs(tr.t_s[i] - t) > 1e-6:
            continue
        xs = NominalState.from_vector(x)
        est = {k: getattr(xs, k)[None] for k in ("p_WB", "q_WB", "v_WB", "b_a", "b_g")}
        truth = {k: getattr(tr, k)[i:i + 1] for k in ("p_WB", "q_WB", "v_WB", "b_a", "b_g")}
        errs.append(state_error_vector(est, truth)[0])
        covs.append(P)
        times.append(float(t))
    recs = [r for r in res.estimator.kf.innovations if t_from is not None and r.t_s >= t_from]
    out: dict = {"nis": nis_summary(recs, gate_probability=res.estimator.cfg.filter.gate_probability)}
    series: dict = {}
    for r in recs:
        if r.accepted:
            s = series.setdefault(r.kind, {"t_s": [], "values": []})
            s["t_s"].append(float(r.t_s))
            s["values"].append(float(r.nis))
    out["_nis_series"] = series  # for the N-run NIS over seeds; not written (innovations.csv has it)
    if errs:
        e, P = np.array(errs), np.array(covs)
        for key, v, dof in (("pose_nees", nees(e[:, :6], P[:, :6, :6]), 6), ("state_nees", nees(e, P), 15)):
            out[key] = nees_summary(v, dof) | {"t_s": times, "values": v.tolist()}
    return out


def _over_runs(series: list[dict], dof: int, prob: float) -> dict:
    """:func:`anees_over_runs` on per-seed ``{"t_s", "values"}``, matched by time to 1 ms."""
    grid = sorted({round(t, 3) for s in series for t in s["t_s"]})
    col = {t: j for j, t in enumerate(grid)}
    v = np.full((len(series), len(grid)), np.nan)
    for i, s in enumerate(series):
        for t, x in zip(s["t_s"], s["values"]):
            v[i, col[round(t, 3)]] = x
    r = anees_over_runs(v, dof, prob)
    return {k: r[k] for k in ("dof", "runs", "times", "bounds_full", "fraction_inside", "fraction_below", "fraction_above", "mean")}


def consistency_over_seeds(per_seed: list[dict], prob: float = 0.95, gate_probability: float | None = None) -> dict:
    """Filter consistency averaged over the seeds, by Bar-Shalom's N-run check: at each snapshot
    time (NEES) or update time (NIS) the seeds' average against chi-square(dof N)/N, and the
    fraction of times inside (about ``prob`` for a consistent filter). The NIS is also pooled per
    update type over all seeds and times (a consistent filter's innovations are white, so the
    pooled mean is a sharper check), against the interval of a chi-square cut at the filter's
    gate (``gate_probability``: only accepted updates are counted). Matched by time to 1 ms."""
    out: dict = {}
    for key, dof in (("pose_nees", 6), ("state_nees", 15)):
        series = [m[key] for m in per_seed if key in m]
        if len(series) == len(per_seed):
            out[key] = _over_runs(series, dof, prob)
    nis: dict = {}
    for m in per_seed:
        for kind, row in m["nis"].items():
            if "mean_nis" in row:
                acc = nis.setdefault(kind, {"dof": row["dof"], "accepted": 0, "gated": 0, "sum": 0.0})
                acc["accepted"] += row["accepted"]
                acc["gated"] += row["gated"]
                acc["sum"] += row["mean_nis"] * row["accepted"]
    for kind, acc in nis.items():
        mean = acc.pop("sum") / acc["accepted"]
        lo, hi = gated_chi2_bounds(acc["dof"], acc["accepted"], prob, gate_probability)
        acc |= {"mean_nis": mean, "bounds": [lo, hi], "mean_inside": bool(lo <= mean <= hi)}
        series = [m["_nis_series"][kind] for m in per_seed if kind in m.get("_nis_series", {})]
        if len(series) == len(per_seed):
            acc["over_runs"] = _over_runs(series, acc["dof"], prob)
    out["nis"] = nis
    return out


def for_json(m: dict) -> dict:
    """``m`` without what is only kept for the mean over seeds (the NIS series)."""
    out = dict(m)
    if "consistency" in out:
        out["consistency"] = {k: v for k, v in out["consistency"].items() if k != "_nis_series"}
    return out


def write_run(d: Path, ds: Dataset, res: RunResult, m: dict, cfg: "DemoConfig", report: bool = True) -> None:
    """The run folder of one seed, as :mod:`uavpose.eval.run_files` documents it, then report.html."""
    write_tum(Trajectory(res.t_s, res.p_WB, res.q_WB, ds.t0_ns), d / "trajectory.tum")
    write_tum(Trajectory(ds.truth.t_s, ds.truth.p_WB, ds.truth.q_WB, ds.t0_ns), d / "groundtruth.tum")
    write_states(d / "states.csv", res, ds.t0_ns)
    write_innovations(d / "innovations.csv", res, ds.t0_ns)
    write_scale(d, res, ds.t0_ns)
    labels = {"fused": "fused", "vo": "ORB-SLAM", "ins": "INS"}
    table2 = {labels[k]: m[k] for k in labels if k in m}
    atomic_write_text(d / "metrics.json", json.dumps({**for_json(m), "table2": table2}, indent=2))
    atomic_write_text(d / "summary.json", json.dumps({"streams": m["streams"], "updates": m["updates"], "scale": m["scale"]}, indent=2))
    atomic_write_text(d / "config.yaml", dump_yaml(cfg))
    if report:
        write_report(d)


def mean_metrics(per_seed: list[dict], gate_probability: float | None = None) -> dict:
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
        mean["consistency"] = consistency_over_seeds([m["consistency"] for m in per_seed], gate_probability=gate_probability)
    if all("vo_frontend" in m for m in per_seed):
        mean["vo_frontend"] = {k: float(np.mean([m["vo_frontend"][k] for m in per_seed]))
                               for k in ("ate_sim3_m", "path_m", "ate_percent", "fps")
                               if all(m["vo_frontend"].get(k) is not None for m in per_seed)}
    return mean


def run_demo(seeds: list[int], out_dir: Path | None, cfg: DemoConfig | None = None, progress=None, report: bool = True,
             overwrite: bool = False) -> dict:
    """Simulate and run every seed; write the run folder(s) when ``out_dir`` is given.

    One seed: ``out_dir/`` holds the run folder (trajectory.tum, metrics.json, config.yaml,
    states.csv, innovations.csv, scale*.csv, groundtruth.tum, summary.json, report.html).
    Several: one such sub-folder per seed, and ``metrics.json`` and ``config.yaml`` at the top
    with the per-seed values and their mean. ``cfg.vo_frontend``: the VO poses come from
    :mod:`uavpose.vo` on frames rendered along the flight (:func:`uavpose.sim.frontend_loop.frontend_dataset`)
    instead of the emulator, and metrics.json gets a ``vo_frontend`` block (VO-alone Sim(3) ATE).
    ``out_dir`` is written as one output folder (:func:`uavpose.io.output_folder.output_folder`):
    an existing one is replaced only with ``overwrite``, and only when uavpose wrote it.
    """
    if out_dir is None:
        return _run_seeds(seeds, None, cfg or DemoConfig(), progress, report)
    with output_folder(out_dir, overwrite=overwrite) as tmp:
        return _run_seeds(seeds, tmp, cfg or DemoConfig(), progress, report)


def _run_seeds(seeds: list[int], out_dir: Path | None, cfg: DemoConfig, progress, report: bool) -> dict:
    per_seed = []
    for seed in seeds:
        ds = simulate(cfg.scenario, seed, cfg.sim)
        fe = None
        if cfg.vo_frontend:  # rendered frames -> uavpose.vo -> the dataset's VO (issue 5, item 4)
            ds, fe = frontend_dataset(ds, cfg.frontend)
        res = run_pipeline(ds, cfg.estimator)
        m = score_run(ds, res)
        if fe is not None:
            m["vo_frontend"] = frontend_metrics(fe)
        m["seed"] = seed
        per_seed.append(m)
        if out_dir is not None:
            d = Path(out_dir) if len(seeds) == 1 else Path(out_dir) / f"seed_{seed:02d}"
            write_run(d, ds, res, m, cfg, report=report)
        if progress is not None:
            progress(seed)
    if len(seeds) == 1:
        return per_seed[0]
    result = {"seeds": per_seed, "mean": mean_metrics(per_seed, cfg.estimator.filter.gate_probability)}
    if out_dir is not None:
        atomic_write_text(Path(out_dir) / "metrics.json", json.dumps({**result, "seeds": [for_json(m) for m in per_seed]}, indent=2))
        atomic_write_text(Path(out_dir) / "config.yaml", dump_yaml(cfg))
    return result


def summary_rows(result: dict) -> dict:
    """The rows for :func:`uavpose.eval.table2.format_table2` (mean over seeds when several)."""
    m = result.get("mean", result)
    labels = {"fused": "fused", "vo": "ORB-SLAM", "ins": "INS"}  # paired with the paper's rows
    return {labels[k]: m[k] for k in ("fused", "vo", "ins") if k in m}

