"""The files of a run folder (names and columns as :mod:`uavpose.eval.run_files` documents them),
written by :func:`write_run_folder` for ``uavpose run`` and ``uavpose demo`` alike.

The caller builds the folder under a temporary name and renames it at the end
(:func:`uavpose.io.output_folder.output_folder`); every stamp is the recording's absolute time in
seconds (``t0_ns`` + ``t_s``), printed exactly from int64 nanoseconds.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..config import dump_yaml
from ..errors import UavposeError
from ..eval.run_files import INNOVATION_COLUMNS, SCALE_COLUMNS, SCALE_PAIR_COLUMNS, STATE_COLUMNS, TIME_OFFSET_COLUMNS
from ..io.assemble import to_ns
from ..io.atomic import atomic_open, atomic_write_text
from ..io.trajectory import Trajectory, format_seconds, write_tum
from ..pipeline import RunResult
from ..replay import scale_in_use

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


def write_json(path: Path, obj: Any, strict: bool = True) -> None:
    """``obj`` as indented JSON. ``strict``: non-finite floats as null (:func:`json_safe`) and a
    final newline; else as Python's json writes them (NaN, Infinity), no final newline."""
    if strict:
        atomic_write_text(path, json.dumps(json_safe(obj), indent=2) + "\n")
    else:
        atomic_write_text(path, json.dumps(obj, indent=2))


def _stamps(t_s: np.ndarray, t0_ns: int) -> list[str]:
    return [format_seconds(t) for t in to_ns(t_s, t0_ns).tolist()]


def write_states(path: Path, res: RunResult, t0_ns: int, replayed: np.ndarray | None = None) -> None:
    """``states.csv``: STATE_COLUMNS then ``flag_imu_gap``, ``flag_fusing``, ``flag_replayed``."""
    lam, sig_lam = scale_in_use(res)
    fusing_since = res.scale.fusing_since_s
    fusing = np.zeros(len(res.t_s), bool) if fusing_since is None else res.t_s >= fusing_since
    has_vo = res.counts["vo"].read > 0
    phase = np.where(fusing | (not has_vo), "fuse", "scale")
    sd = res.sigma
    numeric = np.column_stack([res.p_WB, res.v_WB, res.q_WB, res.b_a, res.b_g, lam, sd[:, 0:3], sd[:, 3:6],
                               sd[:, 6:9], sd[:, 9:12], sd[:, 12:15], sig_lam])
    replayed = np.zeros(len(res.t_s), bool) if replayed is None else replayed
    flags = np.column_stack([res.imu_gap, fusing, replayed]).astype(int)
    header = ",".join(STATE_COLUMNS + tuple(f"flag_{f}" for f in HEALTH_FLAGS))
    line = "%s," + ",".join(["%.10g"] * numeric.shape[1]) + ",%s," + ",".join(["%d"] * flags.shape[1]) + "\n"  # nan: "nan"
    with atomic_open(path) as f:
        f.write(header + "\n")
        f.writelines(line % (t, *row, ph, *fl)
                     for t, row, ph, fl in zip(_stamps(res.t_s, t0_ns), numeric.tolist(), phase.tolist(), flags.tolist()))


def write_innovations(path: Path, res: RunResult, t0_ns: int) -> None:
    recs = res.innovations
    with atomic_open(path) as f:
        f.write(",".join(INNOVATION_COLUMNS) + "\n")
        stamps = _stamps(np.array([r.t_s for r in recs]), t0_ns) if recs else []
        for t, r in zip(stamps, recs):
            f.write(f"{t},{r.kind},{r.nis:.6g},{r.dof},{int(r.accepted)}\n")


def write_scale(run_dir: Path, res: RunResult, t0_ns: int) -> None:
    """``scale.csv`` (the WLS after each used pair) and ``scale_pairs.csv`` (every pair)."""
    sc = res.scale
    with atomic_open(run_dir / "scale.csv") as f:
        f.write(",".join(SCALE_COLUMNS) + "\n")
        if sc.history:
            stamps = _stamps(np.array([h[0] for h in sc.history]), t0_ns)
            for t, (_, lam, sig, n) in zip(stamps, sc.history):
                f.write(f"{t},{lam:.10g},{sig:.6g},{n}\n")
    w = iter(sc.weights.tolist())
    with atomic_open(run_dir / "scale_pairs.csv") as f:
        f.write(",".join(SCALE_PAIR_COLUMNS) + "\n")
        for p in sc.pairs:
            f.write(f"{p.z:.10g},{p.h:.10g},{next(w) if p.used else 0.0:.6g},{int(p.used)}\n")


def write_time_offset(path: Path, res: RunResult, t0_ns: int) -> None:
    """``time_offset.csv``: t_d and its sigma [s] after each accepted VO pose (docs/design.md 3.9)."""
    with atomic_open(path) as f:
        f.write(",".join(TIME_OFFSET_COLUMNS) + "\n")
        if res.time_offset:
            for t, (_, td, sig) in zip(_stamps(np.array([r[0] for r in res.time_offset]), t0_ns), res.time_offset):
                f.write(f"{t},{td:.9g},{sig:.6g}\n")


@dataclass(frozen=True)
class RunFiles:
    """What a run folder holds beside the :class:`~uavpose.pipeline.RunResult`'s own files."""

    config: Any  # config.yaml: the resolved config (a config dataclass)
    summary: dict  # summary.json
    metrics: dict | None = None  # metrics.json, when there is a truth
    groundtruth: Trajectory | None = None  # groundtruth.tum: the truth in W, on the recording's epoch
    replayed: np.ndarray | None = None  # states.csv's flag_replayed (None: no row replayed)
    report: str = "record"  # report.html: "record" (a failure noted in summary.json), "raise" or "skip"
    strict_json: bool = True  # write_json's ``strict``; False keeps the demo's files as they were

    def __post_init__(self) -> None:
        if self.report not in ("record", "raise", "skip"):
            raise ValueError(f"RunFiles.report: expected 'record', 'raise' or 'skip', got {self.report!r}")


def write_run_folder(run_dir: Path, res: RunResult, t0_ns: int, files: RunFiles) -> None:
    """Every file of the run folder into ``run_dir``; ``report.html`` last, from the files."""
    write_tum(Trajectory(res.t_s, res.p_WB, res.q_WB, t0_ns), run_dir / "trajectory.tum")
    if files.groundtruth is not None:
        write_tum(files.groundtruth, run_dir / "groundtruth.tum")
    write_states(run_dir / "states.csv", res, t0_ns, files.replayed)
    write_innovations(run_dir / "innovations.csv", res, t0_ns)
    write_scale(run_dir, res, t0_ns)
    write_time_offset(run_dir / "time_offset.csv", res, t0_ns)
    atomic_write_text(run_dir / "config.yaml", dump_yaml(files.config))
    if files.metrics is not None:
        write_json(run_dir / "metrics.json", files.metrics, files.strict_json)
    if files.report == "record":
        files.summary["report"] = "report.html"
    write_json(run_dir / "summary.json", files.summary, files.strict_json)
    if files.report != "skip":
        _write_report(run_dir, files)


def _write_report(run_dir: Path, files: RunFiles) -> None:
    from ..eval.report import write_report

    if files.report == "raise":
        write_report(run_dir)
        return
    try:
        write_report(run_dir)
    except UavposeError as e:
        files.summary["report"] = None
        files.summary["report_error"] = str(e)
        write_json(run_dir / "summary.json", files.summary, files.strict_json)
