"""The results of a batch: one flat row per task in ``results.parquet`` and ``results.csv``, the
filter's consistency over the runs of each (scenario, VO error, variant) in ``consistency.json``,
and ``batch_report.html`` (:mod:`uavpose.eval.batch_report`).

Columns: the task (``name kind input seed variant slow_error p.<parameter>``), ``config_hash``,
``status error attempts resumed host pid started_s wall_s``, then the metrics: the Table 2 blocks
``<fused|vo|ins>.<axis>.<max|std|rmse>`` [m, deg], ``ate_se3_rmse_m``, ``scale.<estimate|truth|
sigma|pairs>``, ``pose_nees.<mean|mean_inside|fraction_inside_single>``, ``state_nees.*`` and
``nis.<kind>.<mean|accepted|gated|mean_inside>`` (simulated runs; the NEES needs the truth's
velocity and biases).
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

from ..eval.batch_report import write_batch_report
from ..eval.consistency import consistency_over_runs
from ..eval.table2 import AXES, STATS
from ..io.atomic import atomic_open, atomic_write_text
from .batch_spec import BatchSpec

TASK_COLUMNS = ("name", "kind", "input", "seed", "variant", "slow_error")
RUN_COLUMNS = ("config_hash", "status", "error", "attempts", "resumed", "host", "pid", "started_s", "wall_s")


def _metric_columns(m: dict) -> dict:
    out: dict = {}
    for method in ("fused", "vo", "ins"):
        for ax in AXES:
            for st in STATS:
                out[f"{method}.{ax}.{st}"] = m.get(method, {}).get(ax, {}).get(st)
    out["ate_se3_rmse_m"] = m.get("ate_se3_rmse_m")
    for k in ("estimate", "truth", "sigma", "pairs"):
        out[f"scale.{k}"] = (m.get("scale") or {}).get(k)
    c = m.get("consistency") or {}
    for key in ("pose_nees", "state_nees"):
        for k in ("mean", "mean_inside", "fraction_inside_single"):
            out[f"{key}.{k}"] = (c.get(key) or {}).get(k)
    for kind, r in sorted((c.get("nis") or {}).items()):
        for k, src in (("mean", "mean_nis"), ("accepted", "accepted"), ("gated", "gated"), ("mean_inside", "mean_inside")):
            out[f"nis.{kind}.{k}"] = r.get(src)
    return out


def flat_row(row: dict) -> dict:
    """A task's row (:func:`uavpose.app.batch_task.run_task`) as one line of the results table."""
    out = {k: row.get(k) for k in TASK_COLUMNS}
    out |= {f"p.{k}": json.dumps(v) for k, v in (row.get("params") or {}).items()}
    out |= {k: row.get(k) for k in RUN_COLUMNS}
    out["resumed"] = bool(row.get("resumed", False))
    return out | _metric_columns(row.get("metrics") or {})


def _columns(flat: list[dict]) -> list[str]:
    cols: list[str] = []
    for r in flat:
        cols += [k for k in r if k not in cols]
    return cols


def write_tables(out: Path, rows: list[dict]) -> list[dict]:
    """``results.parquet`` and ``results.csv`` (atomically); the flat rows."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    flat = [flat_row(r) for r in rows]
    cols = _columns(flat)
    table = pa.Table.from_pydict({c: [r.get(c) for r in flat] for c in cols})
    with atomic_open(out / "results.parquet", "wb") as f:
        pq.write_table(table, f)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in flat:
        w.writerow({c: "" if r.get(c) is None else (repr(r[c]) if isinstance(r[c], float) else r[c]) for c in cols})
    atomic_write_text(out / "results.csv", buf.getvalue())
    return flat


def group_key(row: dict) -> str:
    """The runs one consistency check pools: same scenario, VO error model and variant."""
    return f"{row['input']}-{row['slow_error']}__{row['variant']}"


def consistency_groups(spec: BatchSpec, rows: list[dict]) -> dict:
    """Per group of simulated runs that finished: :func:`uavpose.eval.consistency.consistency_over_runs`."""
    gates = {t.name: t.demo["estimator"]["filter"]["gate_probability"] for t in spec.tasks if t.kind == "simulation"}
    groups: dict[str, list[dict]] = {}
    for r in rows:
        if r["kind"] == "simulation" and r["status"] == "ok" and (r["metrics"] or {}).get("consistency"):
            groups.setdefault(group_key(r), []).append(r)
    out = {}
    for key, members in groups.items():
        c = consistency_over_runs([r["metrics"]["consistency"] for r in members],
                                  gate_probability=gates[members[0]["name"]])
        out[key] = {"runs": len(members), **c}
    return out


def write_results(out: Path, spec: BatchSpec, rows: list[dict]) -> dict:
    """The tables, ``consistency.json`` and ``batch_report.html`` of ``rows``; the batch's summary."""
    flat = write_tables(out, rows)
    consistency = consistency_groups(spec, rows)
    atomic_write_text(out / "consistency.json", json.dumps(consistency, indent=2) + "\n")
    failed = [r for r in flat if r["status"] != "ok"]
    write_batch_report(out / "batch_report.html", flat, consistency, title=f"uavpose batch: {spec.path.name}")
    return {"tasks": len(spec.tasks), "finished": len(rows), "ok": len(flat) - len(failed), "failed": failed,
            "consistency": consistency, "results": str(out / "results.parquet"), "report": str(out / "batch_report.html")}


__all__ = ["consistency_groups", "flat_row", "group_key", "write_results", "write_tables"]
