"""One self-contained HTML report of a run directory (files described in ``run_files.py``).

``write_report(run_dir)`` reads what the directory holds and writes ``report.html`` beside it
(atomically): images are embedded as base64 PNG, styles and the one small script are inline, so
the file references nothing outside itself. A missing optional file makes its section say
"not available". The inline script marks ``<body>`` with ``data-images-ok``, ``data-images-total``
and ``data-errors`` once the page has loaded (for the headless-browser test).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jinja2
import numpy as np
import yaml

from ..errors import InputError
from ..geometry import quats_to_rots, rots_to_rpy
from ..io.asl_yaml import SAFE_LOADER
from ..io.atomic import atomic_write_text
from ..io.output_folder import MARKER, final_name
from ..io.trajectory import Trajectory
from . import plots
from .association import associate, associate_trajectories
from .consistency import nis_summary
from .figure_jobs import FigureJob, draw_all
from .metrics import ate
from .alignment import align
from .run_files import (
    HEALTH_FLAG_PREFIX,
    INNOVATION_COLUMNS,
    SCALE_COLUMNS,
    SCALE_PAIR_COLUMNS,
    TIME_OFFSET_COLUMNS,
    columns_xyz,
    read_csv_columns,
    read_json,
    stream_counts,
    table2_rows,
)
from .table2 import PAPER_TABLE2, TABLE_AXES, STATS, axis_errors, format_table2, table2_blocks
from .trajectory import load_trajectory

TEMPLATES = Path(__file__).parent / "templates"
DEFAULT_GATE_PROBABILITY = 0.999  # docs/design.md 3.3, used when config.yaml does not say


def _find_key(tree: Any, key: str) -> Any:
    if isinstance(tree, dict):
        if key in tree:
            return tree[key]
        for v in tree.values():
            found = _find_key(v, key)
            if found is not None:
                return found
    return None


def _section(sid: str, title: str, available: bool = True, **kw: Any) -> dict:
    return {"id": sid, "title": title, "available": available, "images": [], "tables": [], "pre": None, "note": None} | kw


def _optional_csv(run_dir: Path, name: str, required: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    path = run_dir / name
    return read_csv_columns(path, required) if path.exists() else None


def _states_trajectory(states: dict[str, np.ndarray]) -> Trajectory:
    p, q = columns_xyz(states, "p"), [states.get(f"q_{a}") for a in "wxyz"]
    if p is None or any(c is None for c in q):
        raise InputError("states.csv: needs t, p_x..p_z, q_w..q_z to stand in for trajectory.tum")
    return Trajectory(states["t"], p, np.column_stack(q))


def _series(t: np.ndarray, values: np.ndarray, *args: Any, **kw: Any) -> FigureJob:
    """:func:`plots.series_figure` as a job: one panel per column of ``values``."""
    return FigureJob(plots.series_figure, (t, values, *args), kw, cost=values.shape[1])


def _rpy_deg(traj: Trajectory) -> np.ndarray:
    return np.degrees(np.unwrap(rots_to_rpy(quats_to_rots(traj.q_wxyz)), axis=0))  # no jumps at +-180 in plots


def _states_sections(est: Trajectory, gt: Trajectory | None, states: dict | None) -> list[dict]:
    t_gt = gt.t_s if gt is not None else None
    sig = (lambda name: columns_xyz(states, name)) if states is not None else (lambda name: None)
    sig_th = sig("sigma_th")
    att_sig = np.degrees(sig_th) if sig_th is not None else None
    src = _states_trajectory(states) if states is not None else est
    figs = [
        _series(src.t_s, src.p, ("x", "y", "z"), "m", sig("sigma_p"), t_gt, gt.p if gt is not None else None,
                "position p_WB"),
        _series(src.t_s, _rpy_deg(src), ("roll", "pitch", "yaw"), "deg", att_sig, t_gt,
                _rpy_deg(gt) if gt is not None else None, "attitude (ZYX Euler)"),
    ]
    sec = _section("states", "States over time", images=figs)
    if states is None:
        sec["note"] = "states.csv not available: estimate from trajectory.tum, no 3σ bands."
    else:
        sec["note"] = "Bands ±3σ; attitude bands use σ of the local error δθ (small-angle reading)."
        for prefix, name, unit in (("v", "velocity v_WB", "m/s"), ("ba", "accelerometer bias", "m/s²"),
                                   ("bg", "gyro bias", "rad/s")):
            values = columns_xyz(states, prefix)
            if values is not None:
                sec["images"].append(_series(src.t_s, values, ("x", "y", "z"), unit, sig(f"sigma_{prefix}"),
                                             title=name))
    return [sec]


def _error_section(est: Trajectory, gt: Trajectory | None, states: dict | None) -> dict:
    if gt is None:
        return _section("errors", "Error over time", available=False, note="groundtruth.tum not available.")
    est_a, gt_a = associate_trajectories(est, gt, max_gap_s=0.01)
    err = axis_errors(est_a, gt_a)
    values = np.column_stack([err[a] for a in ("x", "y", "z", "roll", "pitch", "yaw")])
    sigma = None
    if states is not None and columns_xyz(states, "sigma_p") is not None and columns_xyz(states, "sigma_th") is not None:
        i_est, i_st = associate(est_a.t_s, states["t"], max_gap_s=1e-3)
        sigma = np.full_like(values, np.nan)
        sigma[i_est] = np.column_stack([columns_xyz(states, "sigma_p"), np.degrees(columns_xyz(states, "sigma_th"))])[i_st]
    half = [_series(est_a.t_s, values[:, s], names, unit, None if sigma is None else sigma[:, s],
                    title=f"error estimate − truth ({unit}), no alignment")
            for s, names, unit in ((slice(0, 3), ("x", "y", "z"), "m"), (slice(3, 6), ("roll", "pitch", "yaw"), "deg"))]
    return _section("errors", "Error over time", images=half,
                    note=f"{len(est_a)} samples associated within 10 ms; bands ±3σ of the filter.")


def _table2_section(est: Trajectory, gt: Trajectory | None, metrics: Any) -> dict:
    rows = table2_rows(metrics)
    source = "metrics.json"
    if rows is None and gt is not None:
        rows, source = {"this run": table2_blocks(est, gt)}, "computed from trajectory.tum and groundtruth.tum"
    if rows is None:
        return _section("table2", "Table 2", available=False, note="metrics.json and groundtruth.tum not available.")
    head = ["method", "stat"] + [f"{a} ({'m' if a in ('x', 'y') else 'deg'})" for a in TABLE_AXES]
    body = []
    for label, blocks in list(rows.items()) + [(f"paper: {k}", v) for k, v in PAPER_TABLE2.items()]:
        for stat in STATS:
            if any(stat in blocks.get(a, {}) for a in TABLE_AXES):
                cells = [blocks.get(a, {}).get(stat) for a in TABLE_AXES]
                body.append([label, stat] + ["–" if c is None else f"{c:.3f}" for c in cells])
    tables = [{"head": head, "rows": body}]
    if gt is not None:
        est_a, gt_a = associate_trajectories(est, gt, max_gap_s=0.01)
        ate_rows = []
        for method in ("none", "se3"):
            res = ate(align(est_a, gt_a, method)[0], gt_a)
            ate_rows.append([method] + [f"{res['trans'][k]:.4f}" for k in ("rmse", "mean", "median", "std", "max")]
                            + [f"{res['rot_deg']['rmse']:.3f}"])
        tables.append({"head": ["ATE alignment", "rmse m", "mean", "median", "std", "max", "rot rmse deg"], "rows": ate_rows})
    return _section("table2", "Table 2 (paper layout)", tables=tables, pre=format_table2(rows), note=f"Source: {source}.")


def _scale_section(run_dir: Path) -> dict:
    scale = _optional_csv(run_dir, "scale.csv", SCALE_COLUMNS)
    pairs = _optional_csv(run_dir, "scale_pairs.csv", SCALE_PAIR_COLUMNS)
    if scale is None and pairs is None:
        return _section("scale", "Monocular scale", available=False, note="scale.csv and scale_pairs.csv not available.")
    note = None
    if scale is not None and len(scale["t"]):
        lam, sig = scale["estimate"][-1], scale["sigma"][-1]
        note = f"final λ̂ = {lam:.5g} ± {sig:.2g} (σ_λ/λ̂ = {sig / lam:.2%}), {int(scale['n_pairs'][-1])} pairs."
    return _section("scale", "Monocular scale", images=[FigureJob(plots.scale_figure, (scale, pairs), cost=3.5)],
                    note=note)


def _time_offset_section(run_dir: Path) -> dict:
    """t_d and its ±3σ over time (docs/design.md 3.9), from time_offset.csv."""
    td = _optional_csv(run_dir, "time_offset.csv", TIME_OFFSET_COLUMNS)
    if td is None or len(td["t"]) == 0:
        return _section("time_offset", "Camera-IMU time offset", available=False,
                        note="time_offset.csv not available or empty (t_d not estimated, or no VO pose fused).")
    ms = 1e3 * np.column_stack([td["estimate"], td["sigma"]])
    band = np.column_stack([ms[:, 1], np.full(len(ms), np.nan)])  # ±3σ about t_d; none about σ
    fig = _series(td["t"], ms, ("t_d", "σ(t_d)"), "ms", band, title="t_d: a VO pose stamped t shows the body at t + t_d")
    note = f"final t_d = {ms[-1, 0]:.2f} ± {ms[-1, 1]:.2f} ms (1σ), over {len(td['t'])} VO poses."
    return _section("time_offset", "Camera-IMU time offset", images=[fig], note=note)


def _innovation_sections(run_dir: Path, gate_probability: float) -> list[dict]:
    innov = _optional_csv(run_dir, "innovations.csv", INNOVATION_COLUMNS)
    counts = stream_counts(run_dir)
    if innov is not None and len(innov["t"]) == 0:
        innov = None
    if innov is None:
        nis_sec = _section("innovations", "Innovations and NIS", available=False, note="innovations.csv not available.")
    else:
        records = [{"type": k, "nis": n, "dof": d, "accepted": a > 0.5}
                   for k, n, d, a in zip(innov["type"], innov["nis"], innov["dof"], innov["accepted"])]
        summary = nis_summary(records, gate_probability=gate_probability)
        rows = [[k, v["dof"], v["n"], v["accepted"], v["gated"], f"{v.get('mean_nis', float('nan')):.3f}",
                 "–" if "bounds" not in v else f"[{v['bounds'][0]:.3f}, {v['bounds'][1]:.3f}]"] for k, v in summary.items()]
        nis_sec = _section("innovations", "Innovations and NIS",
                           images=[FigureJob(plots.nis_figure, (innov, gate_probability), cost=1.5 * len(summary))],
                           tables=[{"head": ["type", "dof", "updates", "accepted", "gated", "mean NIS (accepted)", "95% bounds (χ² cut at the gate)"], "rows": rows}],
                           note=f"Gate lines at χ²(dof) quantile {gate_probability}.")
    if innov is None and counts is None:
        return [nis_sec, _section("streams", "What each stream contributed", available=False,
                                  note="innovations.csv, streams.csv and summary.json not available.")]
    stream_rows = [[s, c["used"], c["gated"], c["late"]] for s, c in (counts or {}).items()]
    streams = _section("streams", "What each stream contributed",
                       images=[FigureJob(plots.streams_figure, (innov, counts), cost=2.6)],
                       tables=[{"head": ["stream", "used", "gated", "late"], "rows": stream_rows}] if stream_rows else [])
    return [nis_sec, streams]


def _health_section(states: dict | None) -> dict:
    if states is None:
        return _section("health", "Health flags", available=False, note="states.csv not available.")
    n = len(states["t"])
    rows = [[name[len(HEALTH_FLAG_PREFIX):], int(np.nansum(col > 0.5)), f"{np.nanmean(col > 0.5):.2%}"]
            for name, col in states.items() if name.startswith(HEALTH_FLAG_PREFIX) and col.dtype.kind == "f"]
    tables = [{"head": ["flag", "rows set", "fraction"], "rows": rows}] if rows else []
    if "phase" in states and n:
        phase, t = states["phase"].astype(str), states["t"]
        starts = np.flatnonzero(np.r_[True, phase[1:] != phase[:-1]])
        ends = np.r_[starts[1:] - 1, n - 1]
        tables.append({"head": ["phase", "from t [s]", "to t [s]"],
                       "rows": [[phase[s], f"{t[s]:.3f}", f"{t[e]:.3f}"] for s, e in zip(starts, ends)]})
    return _section("health", "Health flags", tables=tables, note=None if tables else "no flag_* or phase columns.")


def build_context(run_dir: str | Path, workers: int | None = None) -> dict:
    """Everything the template shows, from the files of ``run_dir``; the figures drawn on
    ``workers`` processes (:func:`uavpose.eval.figure_jobs.draw_all`; 1: this one alone)."""
    run_dir = Path(run_dir)
    states = _optional_csv(run_dir, "states.csv", ("t",))
    if (run_dir / "trajectory.tum").exists():
        est = load_trajectory(run_dir / "trajectory.tum")
    elif states is not None:
        est = _states_trajectory(states)
    else:
        raise InputError(f"{run_dir}: neither trajectory.tum nor states.csv found")
    gt = load_trajectory(run_dir / "groundtruth.tum") if (run_dir / "groundtruth.tum").exists() else None
    metrics = read_json(run_dir / "metrics.json") if (run_dir / "metrics.json").exists() else None
    config_path = run_dir / "config.yaml"
    config_text = config_path.read_text() if config_path.exists() else None
    config = yaml.load(config_text, Loader=SAFE_LOADER) if config_text else None  # libyaml's safe loader
    gate = _find_key(config, "gate_probability") or DEFAULT_GATE_PROBABILITY

    traj_fig = FigureJob(plots.trajectory_figure, (est.p, gt.p if gt is not None else None), cost=3.5)
    sections = [_section("trajectory", "Trajectory", images=[traj_fig],
                         note=None if gt is not None else "groundtruth.tum not available: estimate only.")]
    sections += _states_sections(est, gt, states)
    sections.append(_error_section(est, gt, states))
    sections.append(_scale_section(run_dir))
    sections.append(_time_offset_section(run_dir))
    sections += _innovation_sections(run_dir, float(gate))
    sections.append(_table2_section(est, gt, metrics))
    sections.append(_health_section(states))
    sections.append(_section("config", "Resolved config", available=config_text is not None, pre=config_text,
                             note=None if config_text is not None else "config.yaml not available."))
    summary = read_json(run_dir / "summary.json") if (run_dir / "summary.json").exists() else None
    pngs = iter(draw_all([job for sec in sections for job in sec["images"]], workers))
    for sec in sections:
        sec["images"] = [next(pngs) for _ in sec["images"]]
    return {
        "title": f"uavpose run report: {final_name(run_dir)}",
        "n_poses": len(est),
        "t_span": float(est.t_s[-1] - est.t_s[0]),
        "files": sorted(p.name for p in run_dir.iterdir() if p.is_file() and p.name not in ("report.html", MARKER)),
        "summary": summary,
        "sections": sections,
    }


def render_report(context: dict) -> str:
    """The report's HTML text from :func:`build_context`'s result."""
    env = jinja2.Environment(
        loader=jinja2.FileSystemLoader(TEMPLATES),
        autoescape=jinja2.select_autoescape(enabled_extensions=("html", "j2")),
        undefined=jinja2.StrictUndefined,
    )
    return env.get_template("report.html.j2").render(**context)


def write_report(run_dir: str | Path, out_path: str | Path | None = None, workers: int | None = None) -> Path:
    """Write ``report.html`` (or ``out_path``) for ``run_dir``, the figures drawn on ``workers``
    processes (see :func:`build_context`); returns the path written."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise InputError(f"{run_dir}: not a run directory")
    out = Path(out_path) if out_path is not None else run_dir / "report.html"
    atomic_write_text(out, render_report(build_context(run_dir, workers)))
    return out
