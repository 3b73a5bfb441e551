"""The main job: simulate the paper's outdoor flight, run the pipeline, score it like the paper's
Table 2 (fused, VO alone, INS alone), and write the run folder. Library code: returns results,
never prints."""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import Config, VisionConfig, dump_yaml
from ..dataset import Dataset
from ..io.atomic import atomic_write_text
from ..io.output_folder import output_folder
from ..io.trajectory import Trajectory
from ..pipeline import RunResult, run_pipeline
from .run_folder import RunFiles, write_json, write_run_folder
from .scoring import for_json, mean_scores, simulation_scores
from .summary import time_offset_summary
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


# The filter's VO noise with the front end in the loop (uavpose.vo on rendered frames): its
# VO-alone error after Sim(3) alignment (sigma_p) and the attitude's rounded up (sigma_theta).
# No white sigma makes the pose NEES consistent there: the VO's error in W is dominated by biases
# (the take-off scale's error, V's tilt), not white noise (docs/design.md 13.15).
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
    matched model of the consistency check. The slow error builds up in the map (sim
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


ROW_LABELS = {"fused": "fused", "vo": "ORB-SLAM", "ins": "INS"}  # the scores' methods, as the paper's rows


def write_seed_folder(d: Path, ds: Dataset, res: RunResult, m: dict, cfg: "DemoConfig", report: bool = True) -> None:
    """The run folder of one seed (:func:`uavpose.app.run_folder.write_run_folder`), then report.html."""
    table2 = {ROW_LABELS[k]: m[k] for k in ROW_LABELS if k in m}
    files = RunFiles(config=cfg, summary={"streams": m["streams"], "updates": m["updates"], "scale": m["scale"],
                                          "time_offset": time_offset_summary(res)},
                     metrics={**for_json(m), "table2": table2},
                     groundtruth=Trajectory(ds.truth.t_s, ds.truth.p_WB, ds.truth.q_WB, ds.t0_ns),
                     report="raise" if report else "skip", strict_json=False)
    write_run_folder(d, res, ds.t0_ns, files)


def run_demo(seeds: list[int], out_dir: Path | None, cfg: DemoConfig | None = None, progress=None, report: bool = True,
             overwrite: bool = False, workers: int | None = None) -> dict:
    """Simulate and run every seed; write the run folder(s) when ``out_dir`` is given.

    One seed: ``out_dir/`` holds the run folder (trajectory.tum, metrics.json, config.yaml,
    states.csv, innovations.csv, scale*.csv, groundtruth.tum, summary.json, report.html).
    Several: one such sub-folder per seed, and ``metrics.json`` and ``config.yaml`` at the top
    with the per-seed values and their mean. ``cfg.vo_frontend``: the VO poses come from
    :mod:`uavpose.vo` on frames rendered along the flight (:func:`uavpose.sim.frontend_loop.frontend_dataset`)
    instead of the emulator, and metrics.json gets a ``vo_frontend`` block (VO-alone Sim(3) ATE).
    ``out_dir`` is written as one output folder (:func:`uavpose.io.output_folder.output_folder`):
    an existing one is replaced only with ``overwrite``, and only when uavpose wrote it.
    Several seeds run on ``workers`` forked processes (default: one per CPU this process may use,
    at most one per seed; :func:`seed_workers`), each seed whole in one of them: the same results
    as one after another, in seed order. The front end's seeds run here, one after another (OpenCV
    keeps threads of its own, which a fork does not copy).
    """
    if out_dir is None:
        return _run_seeds(seeds, None, cfg or DemoConfig(), progress, report, workers)
    with output_folder(out_dir, overwrite=overwrite) as tmp:
        return _run_seeds(seeds, tmp, cfg or DemoConfig(), progress, report, workers)


def seed_workers(n_seeds: int, workers: int | None = None) -> int:
    """Processes for ``n_seeds`` seeds: ``workers``, else the CPUs this process may use; at most
    one per seed; 1 where a fork is not possible or not safe (another thread that is not a daemon,
    a server's or a scheduler's: a fork copies only this one, and a lock it held would never be
    released in the child)."""
    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    others = any(t is not threading.current_thread() and not t.daemon for t in threading.enumerate())
    if others or "fork" not in multiprocessing.get_all_start_methods():
        return 1
    return max(1, min(int(workers), n_seeds))


def run_seed(seed: int, out_dir: Path | None, cfg: DemoConfig, report: bool, own_folder: bool) -> dict:
    """One seed: simulate, fuse, score; its run folder in ``out_dir`` (``seed_NN`` below it with
    ``own_folder``) when ``out_dir`` is given. Returns its scores."""
    ds = simulate(cfg.scenario, seed, cfg.sim)
    fe = None
    if cfg.vo_frontend:  # rendered frames -> uavpose.vo -> the dataset's VO
        ds, fe = frontend_dataset(ds, cfg.frontend)
    res = run_pipeline(ds, cfg.estimator)
    m = simulation_scores(ds, res)
    if fe is not None:
        m["vo_frontend"] = frontend_metrics(fe)
    m["seed"] = seed
    if out_dir is not None:
        write_seed_folder(Path(out_dir) / f"seed_{seed:02d}" if own_folder else Path(out_dir), ds, res, m, cfg,
                          report=report)
    return m


def _seed_results(seeds: list[int], out_dir: Path | None, cfg: DemoConfig, report: bool, workers: int | None):
    """Each seed's scores, in seed order, as it finishes: here, or on a pool of forked processes
    (the code and data inherited, no script run again as spawn would; its workers are daemons, so
    each report draws its figures in its worker alone)."""
    tasks = [(seed, out_dir, cfg, report, len(seeds) > 1) for seed in seeds]
    n = 1 if cfg.vo_frontend else seed_workers(len(seeds), workers)  # OpenCV's own threads: not forked
    if n == 1:
        yield from (run_seed(*t) for t in tasks)
        return
    with multiprocessing.get_context("fork").Pool(n) as pool:
        yield from pool.imap(_run_seed_task, tasks)


def _run_seed_task(task: tuple) -> dict:
    return run_seed(*task)


def _run_seeds(seeds: list[int], out_dir: Path | None, cfg: DemoConfig, progress, report: bool,
               workers: int | None = None) -> dict:
    per_seed = []
    for seed, m in zip(seeds, _seed_results(seeds, out_dir, cfg, report, workers)):
        per_seed.append(m)
        if progress is not None:
            progress(seed)
    if len(seeds) == 1:
        return per_seed[0]
    result = {"seeds": per_seed, "mean": mean_scores(per_seed, cfg.estimator.filter.gate_probability)}
    if out_dir is not None:
        write_json(Path(out_dir) / "metrics.json", {**result, "seeds": [for_json(m) for m in per_seed]}, strict=False)
        atomic_write_text(Path(out_dir) / "config.yaml", dump_yaml(cfg))
    return result


def summary_rows(result: dict) -> dict:
    """The rows for :func:`uavpose.eval.table2.format_table2` (mean over seeds when several)."""
    m = result.get("mean", result)
    return {ROW_LABELS[k]: m[k] for k in ("fused", "vo", "ins") if k in m}

