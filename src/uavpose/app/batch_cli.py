"""The ``uavpose batch`` subcommand: its arguments and the command (parse, call
:func:`uavpose.app.batch_engine.run_batch`, print). Registered by :mod:`uavpose.cli`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .options import worker_count


def add_batch(sub) -> None:
    b = sub.add_parser("batch", help="run a spec of simulations and recordings x config variants on Ray (or a process pool)")
    b.add_argument("spec", help="the batch spec YAML (simulations, recordings, variants)")
    b.add_argument("--out", required=True, help="batch folder (runs/, results.parquet, results.csv, batch_report.html); "
                   "a re-run skips the tasks already complete")
    b.add_argument("--address", help="an existing Ray cluster: auto, HOST:PORT or ray://HOST:PORT (default: a local Ray)")
    b.add_argument("--workers", type=worker_count, help="tasks at once (default: this machine's cores)")
    b.add_argument("--engine", default="auto",
                   help="auto, ray or process: Ray, or a local process pool (auto: Ray when installed)")
    b.set_defaults(func=cmd_batch)


def _progress():
    from tqdm import tqdm

    bar: dict = {}

    def on_start(total: int, skipped: int) -> None:
        bar["bar"] = tqdm(total=total, initial=skipped, unit="task", file=sys.stderr, dynamic_ncols=True)

    def on_row(row: dict) -> None:
        bar["bar"].update(1)
        if row["status"] != "ok":
            bar["bar"].write(f"uavpose: task {row['name']} failed: {row['error']}", file=sys.stderr)

    return on_start, on_row, bar


def cmd_batch(args: argparse.Namespace) -> int:
    on_start, on_row, bar = _progress()
    try:
        from .batch_engine import run_batch

        s = run_batch(args.spec, Path(args.out), address=args.address, workers=args.workers, engine=args.engine,
                      on_row=on_row, on_start=on_start)
    finally:
        if "bar" in bar:
            bar["bar"].close()
    print(f"{s['tasks']} tasks on {s['engine']}: {s['ran']} run, {s['skipped']} complete already; "
          f"{s['ok']} ok, {len(s['failed'])} failed")
    for r in s["failed"]:
        print(f"failed: {r['name']}: {r['error']}")
    for key, c in s["consistency"].items():
        parts = [f"{n} NEES {c[n]['mean']:.3f} inside at {c[n]['fraction_inside']:.1%}" for n in ("pose_nees", "state_nees") if n in c]
        parts += [f"NIS {k} {r['mean_nis']:.3f} in [{r['bounds'][0]:.3f}, {r['bounds'][1]:.3f}]" for k, r in c["nis"].items()]
        print(f"consistency {key} ({c['runs']} runs): " + "; ".join(parts))
    print(f"wrote {s['results']}, results.csv, consistency.json, {s['report']}")
    return 1 if s["failed"] else 0
