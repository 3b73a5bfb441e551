"""Frames per second of the VO on 752x480 rendered images, one core, split by stage.

Usage: python benchmarks/vo_fps.py [--frames 200] [--seed 3]
Frames are rendered first (not timed); then every frame goes through VisualOdometry.process.
Stages: extract (ORB), track (projection search + pose, first pass), pose (PnP fallback and
refinement), keyframe (new points, fusion, culling, bounds), ba (local bundle adjustment),
init (two-view initialization). A script, not a test: it asserts nothing.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from vo.vo_helpers import camera_path  # noqa: E402

from uavpose.sim.render import default_camera, make_world, render_frame  # noqa: E402
from uavpose.vo import TrackingState, VisualOdometry  # noqa: E402
from uavpose.vo.run import STAGES  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cam = default_camera()
    world = make_world(args.seed, n_boxes=25, box_area_m=14, box_height_m=(0.3, 1.5))
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    frames = [render_frame(T, cam, world, rng) for T in camera_path(args.frames)]
    render_ms = (time.perf_counter() - t0) / len(frames) * 1e3
    vo = VisualOdometry(cam)
    per_stage = {s: [] for s in STAGES}
    wall = []
    ok = kf = 0
    for i, img in enumerate(frames):
        t = time.perf_counter()
        r = vo.process(0.05 * i, img)
        wall.append((time.perf_counter() - t) * 1e3)
        ok += r.state == TrackingState.OK
        kf += r.is_keyframe
        for s in STAGES:
            per_stage[s].append(r.timings_ms.get(s, 0.0))
    wall_a = np.array(wall)
    print(f"frames {len(frames)} (752x480), tracked {ok}, keyframes {kf}, render {render_ms:.1f} ms/frame")
    print(f"VO: {1e3 / wall_a.mean():.1f} fps (mean {wall_a.mean():.1f} ms, median {np.median(wall_a):.1f} ms, "
          f"p95 {np.percentile(wall_a, 95):.1f} ms per frame)")
    print(f"{'stage':10s} {'mean ms/frame':>14s} {'median ms':>10s} {'share':>7s}")
    for s in STAGES:
        v = np.array(per_stage[s])
        print(f"{s:10s} {v.mean():14.2f} {np.median(v):10.2f} {v.sum() / wall_a.sum():7.1%}")


if __name__ == "__main__":
    main()
