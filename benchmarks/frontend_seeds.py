"""`uavpose demo --vo-frontend` per seed: the VO front end on rendered frames, fused, one row a seed.

Usage: python benchmarks/frontend_seeds.py [--seeds 0-9] [--jobs 2] [--json out.json]
Each seed runs in its own process (``--jobs`` at a time). Columns: frames tracked of rendered,
segments, VO-alone Sim(3) ATE [% of path], take-off scale estimate against the Sim(3) truth
[% error], accepted, fused RMSE x / y [m], roll / pitch / yaw [deg], wall [s]. The last lines give the
10-seed means beside the paper's fused row (issue 15's Done-when). A script, not a test.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

from uavpose.eval.table2 import PAPER_TABLE2  # noqa: E402

PAPER_FUSED = {ax: PAPER_TABLE2["fused"][ax]["rmse"] for ax in ("x", "y", "roll", "pitch", "yaw")} \
    if "fused" in PAPER_TABLE2 else None


def seed_row(seed: int) -> dict:
    """One seed of the front-end demo, reduced to the figures of the table."""
    import cv2

    from uavpose.app.demo import frontend_demo_config, run_demo
    cv2.setNumThreads(1)
    t0 = time.perf_counter()
    m = run_demo([seed], None, frontend_demo_config(), report=False)
    fe, sc, fu = m["vo_frontend"], m["scale"], m["fused"]
    truth = sc["truth"]
    return {"seed": seed, "frames": fe["frames"], "tracked": fe["tracked"], "segments": fe["segments"],
            "ate_percent": fe["ate_percent"], "scale": sc["estimate"], "scale_truth": truth,
            "scale_err_percent": 100.0 * (sc["estimate"] / truth - 1.0) if truth else float("nan"),
            "accepted": bool(sc["accepted"]), "fusing_since_s": m.get("fusing_since_s"),
            "x": fu["x"]["rmse"], "y": fu["y"]["rmse"], "roll": fu["roll"]["rmse"], "pitch": fu["pitch"]["rmse"],
            "yaw": fu["yaw"]["rmse"], "vo_ms_mean": (1e3 / fe["fps"]) if fe.get("fps") else float("nan"),
            "wall_s": time.perf_counter() - t0}


def parse_seeds(s: str) -> list[int]:
    out: list[int] = []
    for part in s.split(","):
        a, _, b = part.partition("-")
        out += list(range(int(a), int(b or a) + 1))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-9")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", default=None, help="write the rows here too")
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    with ProcessPoolExecutor(args.jobs) as ex:
        rows = list(ex.map(seed_row, seeds))
    print(f"{'seed':>4} {'tracked':>11} {'seg':>3} {'ATE%':>6} {'scale':>8} {'truth':>8} {'err%':>6} {'acc':>3} "
          f"{'x m':>7} {'y m':>7} {'roll':>6} {'pitch':>6} {'yaw':>6} {'ms/fr':>6} {'wall s':>6}")
    for r in rows:
        print(f"{r['seed']:4d} {r['tracked']:5d}/{r['frames']:5d} {r['segments']:3d} {r['ate_percent'] or float('nan'):6.2f} "
              f"{r['scale']:8.2f} {r['scale_truth'] or float('nan'):8.2f} {r['scale_err_percent']:6.2f} "
              f"{'y' if r['accepted'] else 'n':>3} {r['x']:7.3f} {r['y']:7.3f} {r['roll']:6.3f} {r['pitch']:6.3f} "
              f"{r['yaw']:6.3f} {r['vo_ms_mean']:6.1f} {r['wall_s']:6.0f}")
    mean = {ax: float(np.mean([r[ax] for r in rows])) for ax in ("x", "y", "roll", "pitch", "yaw")}
    print("mean " + " ".join(f"{ax} {v:.3f}" for ax, v in mean.items()))
    if PAPER_FUSED:
        print("paper fused " + " ".join(f"{ax} {v:.3f}" for ax, v in PAPER_FUSED.items()))
    n_acc = sum(r["accepted"] for r in rows)
    n_scale = sum(abs(r["scale_err_percent"]) <= 3.0 for r in rows)
    print(f"scale accepted on {n_acc}/{len(rows)} seeds, within 3 % on {n_scale}/{len(rows)}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
