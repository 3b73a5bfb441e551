"""One task of ``uavpose batch``, as it runs on a worker: its run folder ``runs/<name>/`` (what
``uavpose demo`` writes for one seed, or ``uavpose run`` for a recording), then its result row
``tasks/<name>.json``.

The row is written after the run folder is in place (both atomically), so a task is complete when
its row says ``ok`` for the same config hash and its run folder holds the output marker: a re-run
skips it (:func:`completed_row`). A failure is a row too (``status`` "failed", the one-line
error); it is run again next time. Every start appends a line to ``tasks/<name>.starts`` (host,
pid, time), so a task rerun after its worker died shows it (``attempts``).

A task's result depends only on its input, its config and its seed: nothing here reads the worker,
the time or the order beyond the timings and the host that the row records.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import time
from pathlib import Path

from ..config import from_dict
from ..errors import UavposeError
from ..io.atomic import atomic_write_text
from ..io.output_folder import MARKER, output_folder
from ..sim.scenarios import simulate
from .batch_spec import Task
from .demo import DemoConfig, write_seed_folder
from .run_folder import json_safe
from .scoring import recording_scores, simulation_scores, truth_trajectory

ROW_VERSION = 1  # bump when the row's content changes: older rows are then rerun


def config_hash(task: Task) -> str:
    """sha256 (16 hex digits) of everything the task's result depends on."""
    what = {"kind": task.kind, "input": task.input, "seed": task.seed, "demo": task.demo, "options": task.options,
            "config": task.config_yaml, "row_version": ROW_VERSION}
    return hashlib.sha256(json.dumps(what, sort_keys=True, default=str).encode()).hexdigest()[:16]


def row_path(batch_dir: Path, name: str) -> Path:
    return Path(batch_dir) / "tasks" / f"{name}.json"


def run_path(batch_dir: Path, name: str) -> Path:
    return Path(batch_dir) / "runs" / name


def completed_row(batch_dir: Path, task: Task) -> dict | None:
    """The task's row when it finished with this config and its run folder is whole, else None."""
    p = row_path(batch_dir, task.name)
    try:
        row = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    whole = (run_path(batch_dir, task.name) / MARKER).is_file()
    return row if row.get("status") == "ok" and row.get("config_hash") == config_hash(task) and whole else None


def _simulation(task: Task, out: Path, report: bool) -> dict:
    cfg = from_dict(DemoConfig, task.demo, f"task {task.name}")
    ds = simulate(cfg.scenario, task.seed, cfg.sim)
    from ..pipeline import run_pipeline

    res = run_pipeline(ds, cfg.estimator)
    m = simulation_scores(ds, res)
    m["seed"] = task.seed
    m["ate_se3_rmse_m"] = recording_scores(truth_trajectory(ds.truth), ds.truth, res)["ate_se3_rmse_m"]
    with output_folder(out, overwrite=True) as tmp:
        write_seed_folder(tmp, ds, res, m, cfg, report=report)
    return m


def _recording(task: Task, out: Path, config_dir: Path) -> dict:
    from .run import run_recording

    o = task.options
    config_path = None
    if task.config_yaml is not None:
        config_path = config_dir / f"{task.variant}.yaml"
        if not config_path.is_file() or config_path.read_text() != task.config_yaml:
            atomic_write_text(config_path, task.config_yaml)
    s = run_recording(o["input"], out, vo=o.get("vo"), gt=o.get("gt"), range_path=o.get("range"),
                      config_path=config_path, align_window=tuple(o["align_window"]) if "align_window" in o else None,
                      vo_format=o["vo_format"], calib_path=o.get("calib"), overwrite=True, replay=False,
                      vo_frontend={"auto": None, "on": True, "off": False}[o["vo_frontend"]],
                      declination_deg=o.get("declination"))
    m = dict(s.get("metrics", {}).get("table2", {}))
    if "metrics" in s:
        m["ate_se3_rmse_m"] = s["metrics"]["ate_se3_rmse_m"]
    m["scale"] = s["scale"]
    return m


def _start(batch_dir: Path, task: Task) -> int:
    """Note this start in ``tasks/<name>.starts``; the number of starts so far."""
    p = Path(batch_dir) / "tasks" / f"{task.name}.starts"
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "a") as f:
        f.write(f"{socket.gethostname()} {os.getpid()} {time.time():.3f}\n")
    return len(p.read_text().splitlines())


def run_task(task: Task, batch_dir: str, report: bool = True) -> dict:
    """Run ``task`` into ``batch_dir`` and return its row (also ``tasks/<name>.json``).

    A :class:`UavposeError` (or any other exception: a bug must not end the batch) is the row's
    one-line ``error`` with ``status`` "failed"; a worker that dies returns nothing (its engine
    retries the task)."""
    batch_dir = Path(batch_dir)
    row = {"name": task.name, "kind": task.kind, "input": task.input, "seed": task.seed, "variant": task.variant,
           "slow_error": task.slow_error, "params": task.params, "config_hash": config_hash(task),
           "attempts": _start(batch_dir, task), "host": socket.gethostname(), "pid": os.getpid()}
    t0 = time.time()
    try:
        out = run_path(batch_dir, task.name)
        m = _simulation(task, out, report) if task.kind == "simulation" else _recording(
            task, out, batch_dir / "configs")
        row |= {"status": "ok", "error": None, "metrics": json_safe(m)}
    except UavposeError as e:
        row |= {"status": "failed", "error": str(e).splitlines()[0] if str(e) else type(e).__name__, "metrics": None}
    except Exception as e:  # noqa: BLE001 -- recorded, and the rest of the batch goes on
        row |= {"status": "failed", "error": f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}",
                "metrics": None}
    row |= {"started_s": t0, "wall_s": time.time() - t0}
    atomic_write_text(row_path(batch_dir, task.name), json.dumps(row, allow_nan=False) + "\n")
    return row


def worker_died_row(task: Task, error: str) -> dict:
    """The row of a task whose worker died more often than the retries allow."""
    return {"name": task.name, "kind": task.kind, "input": task.input, "seed": task.seed, "variant": task.variant,
            "slow_error": task.slow_error, "params": task.params, "config_hash": config_hash(task), "attempts": None,
            "status": "failed", "error": error, "metrics": None, "started_s": None, "wall_s": None}


__all__ = ["completed_row", "config_hash", "row_path", "run_path", "run_task", "worker_died_row"]
