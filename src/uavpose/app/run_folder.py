"""The files of a run folder (names and columns as :mod:`uavpose.eval.run_files` documents them).

Written by :func:`uavpose.app.run.run_recording` into a fresh temporary folder that it renames at the
end; every stamp is the recording's absolute time in seconds (``t0_ns`` + ``t_s``), printed
exactly from int64 nanoseconds.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..config import Config, dump_yaml
from ..dataset import Dataset
from ..errors import UavposeError
from ..eval.run_files import INNOVATION_COLUMNS, SCALE_COLUMNS, SCALE_PAIR_COLUMNS, STATE_COLUMNS
from ..io.assemble import to_ns
from ..io.atomic import atomic_open, atomic_write_text
from ..io.trajectory import Trajectory, format_seconds, write_tum
from ..pipeline import RunResult

HEALTH_FLAGS = ("imu_gap", "fusing", "replayed")


def json_safe(obj: Any) -> Any:
    """``obj`` with numpy scalars/arrays as Python values and non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(json_safe(obj), indent=2) + "\n")


def _stamps(t_s: np.ndarray, t0_ns: int) -> list[str]:
    return [format_seconds(t) for t in to_ns(t_s, t0_ns).tolist()]


def scale_in_use(res: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """The scale and its sigma the filter used at each output time (NaN before it was accepted),
    from the estimator's log of applied values (the current VO segment's)."""
    est = res.estimator
    lam = np.full(len(res.t_s), np.nan)
    sig = np.full(len(res.t_s), np.nan)
    if est.scale_value is None or est.fusing_since_s is None:
        return lam, sig
    log = est.scale_log or [(est.fusing_since_s, est.scale_value, est.scale_sigma)]
    times = np.array([t for t, _, _ in log])
    idx = np.searchsorted(times, res.t_s, side="right") - 1
    ok = (idx >= 0) & (res.t_s >= est.fusing_since_s)
    lam[ok] = np.array([v for _, v, _ in log])[idx[ok]]
    sig[ok] = np.array([v for _, _, v in log])[idx[ok]]
    return lam, sig


def write_states(path: Path, res: RunResult, t0_ns: int, replayed: np.ndarray | None = None) -> None:
    """``states.csv``: STATE_COLUMNS then ``flag_imu_gap``, ``flag_fusing``."""
    lam, sig_lam = scale_in_use(res)
    fusing_since = res.estimator.fusing_since_s
    fusing = np.zeros(len(res.t_s), bool) if fusing_since is None else res.t_s >= fusing_since
    has_vo = res.estimator.counts["vo"].read > 0
    phase = np.where(fusing | (not has_vo), "fuse", "scale")
    sd = res.sigma
    numeric = np.column_stack([res.p_WB, res.v_WB, res.q_WB, res.b_a, res.b_g, lam, sd[:, 0:3], sd[:, 3:6],
                               sd[:, 6:9], sd[:, 9:12], sd[:, 12:15], sig_lam])
    replayed = np.zeros(len(res.t_s), bool) if replayed is None else replayed
    flags = np.column_stack([res.imu_gap, fusing, replayed]).astype(int)
    header = ",".join(STATE_COLUMNS + tuple(f"flag_{f}" for f in HEALTH_FLAGS))
    with atomic_open(path) as f:
        f.write(header + "\n")
        for t, row, ph, fl in zip(_stamps(res.t_s, t0_ns), numeric.tolist(), phase.tolist(), flags.tolist()):
            f.write(t + "," + ",".join("nan" if v != v else f"{v:.10g}" for v in row) + f",{ph}," + ",".join(map(str, fl)) + "\n")


def write_innovations(path: Path, res: RunResult, t0_ns: int) -> None:
    recs = res.estimator.kf.innovations
    with atomic_open(path) as f:
        f.write(",".join(INNOVATION_COLUMNS) + "\n")
        stamps = _stamps(np.array([r.t_s for r in recs]), t0_ns) if recs else []
        for t, r in zip(stamps, recs):
            f.write(f"{t},{r.kind},{r.nis:.6g},{r.dof},{int(r.accepted)}\n")


def write_scale(run_dir: Path, res: RunResult, t0_ns: int) -> None:
    est = res.estimator.scale
    with atomic_open(run_dir / "scale.csv") as f:
        f.write(",".join(SCALE_COLUMNS) + "\n")
        if est.history:
            stamps = _stamps(np.array([h[0] for h in est.history]), t0_ns)
            for t, (_, lam, sig, n) in zip(stamps, est.history):
                f.write(f"{t},{lam:.10g},{sig:.6g},{n}\n")
    w = iter(est.weights().tolist())
    with atomic_open(run_dir / "scale_pairs.csv") as f:
        f.write(",".join(SCALE_PAIR_COLUMNS) + "\n")
        for p in est.pairs:
            f.write(f"{p.z:.10g},{p.h:.10g},{next(w) if p.used else 0.0:.6g},{int(p.used)}\n")


def write_run_folder(run_dir: Path, ds: Dataset, res: RunResult, cfg: Config, summary: dict,
                     truth_W: Trajectory | None, replayed: np.ndarray | None = None) -> None:
    """Every file of the run folder into ``run_dir``; ``report.html`` last (a failure there is
    recorded in ``summary.json``, the other files stay)."""
    write_tum(Trajectory(res.t_s, res.p_WB, res.q_WB, ds.t0_ns), run_dir / "trajectory.tum")
    write_states(run_dir / "states.csv", res, ds.t0_ns, replayed)
    write_innovations(run_dir / "innovations.csv", res, ds.t0_ns)
    write_scale(run_dir, res, ds.t0_ns)
    atomic_write_text(run_dir / "config.yaml", dump_yaml(cfg))
    if truth_W is not None:
        write_tum(Trajectory(truth_W.t_s, truth_W.p, truth_W.q_wxyz, ds.t0_ns), run_dir / "groundtruth.tum")
        write_json(run_dir / "metrics.json", {"table2": summary["metrics"]["table2"],
                                              "ate_se3_rmse_m": summary["metrics"]["ate_se3_rmse_m"]})
    summary["report"] = "report.html"
    write_json(run_dir / "summary.json", summary)
    from ..eval.report import write_report

    try:
        write_report(run_dir)
    except UavposeError as e:
        summary["report"] = None
        summary["report_error"] = str(e)
        write_json(run_dir / "summary.json", summary)
