"""Speed-up of ``uavpose batch`` over the same seeds run one after another, and their equality.

Usage: python benchmarks/batch_scaling.py [--seeds 100] [--workers 2] [--engine auto|ray|process]
       [--scenario paper-outdoor] [--reports] [--out DIR]

A spec of ``--seeds`` simulated seeds (the white VO model, ``vision.vo_error_model: white``) is run
twice, both timed end to end in this one run: serially, every task through
:func:`uavpose.app.batch_task.run_task` in this process one after another (what ``uavpose demo
--seeds`` does), then by :func:`uavpose.app.batch_engine.run_batch` on ``--workers`` workers
(Ray's start included). Prints both wall times, the ratio, and the largest difference of any
metric between the two runs of a task (expected: 0, at most 1e-12). A script, not a test.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from pathlib import Path

from uavpose.app.batch_engine import run_batch
from uavpose.app.batch_results import flat_row
from uavpose.app.batch_spec import load_spec
from uavpose.app.batch_task import run_task

SKIP = ("host", "pid", "started_s", "wall_s", "resumed", "attempts")


def max_difference(a: list[dict], b: list[dict]) -> float:
    """Largest |a - b| over every numeric metric of matching rows; inf when anything else differs."""
    worst = 0.0
    for x, y in zip(a, b, strict=True):
        for k in set(x) | set(y):
            if k in SKIP:
                continue
            u, v = x.get(k), y.get(k)
            if isinstance(u, float) and isinstance(v, float) and not (math.isnan(u) and math.isnan(v)):
                worst = max(worst, abs(u - v))
            elif u != v and not (isinstance(u, float) and isinstance(v, float)):
                print(f"differs: {x['name']} {k}: {u!r} vs {v!r}")
                worst = math.inf
    return worst


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--engine", default="auto")
    ap.add_argument("--scenario", default="paper-outdoor")
    ap.add_argument("--reports", action="store_true", help="write report.html in every run folder (spec reports: true)")
    ap.add_argument("--out", help="keep the two batch folders here (default: a temporary folder, removed)")
    args = ap.parse_args()
    root = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="batch-scaling-"))
    root.mkdir(parents=True, exist_ok=True)
    spec = root / "spec.yaml"
    spec.write_text(f"simulations:\n  - {{scenario: {args.scenario}, seeds: 0-{args.seeds - 1}}}\n"
                    "variants:\n  - {name: white, overrides: {vision.vo_error_model: white}}\n"
                    f"reports: {'true' if args.reports else 'false'}\n")
    tasks = load_spec(spec).tasks
    t0 = time.perf_counter()
    serial = [flat_row(run_task(t, str(root / "serial"), args.reports)) for t in tasks]
    t_serial = time.perf_counter() - t0
    t0 = time.perf_counter()
    s = run_batch(spec, root / "batch", workers=args.workers, engine=args.engine)
    t_batch = time.perf_counter() - t0
    import pyarrow.parquet as pq

    batch = pq.read_table(root / "batch" / "results.parquet").to_pylist()
    print(f"{len(tasks)} tasks ({args.scenario}, white VO model)")
    print(f"serial, one process:        {t_serial:8.1f} s ({t_serial / len(tasks):.2f} s per task)")
    print(f"uavpose batch, {s['engine']}, {args.workers} workers: {t_batch:8.1f} s")
    print(f"speed-up: {t_serial / t_batch:.2f}x; ok {s['ok']}, failed {len(s['failed'])}")
    print(f"largest metric difference batch vs serial: {max_difference(serial, batch):.3g}")
    if not args.out:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
