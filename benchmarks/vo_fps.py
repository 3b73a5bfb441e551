"""Frames per second of the VO on 752x480 rendered images, one core, split by stage.

Usage: python benchmarks/vo_fps.py [--frames 200] [--seed 3] [--real PATH] [--real-frames 600]
Frames are rendered first (not timed); then every frame goes through VisualOdometry.process.
``--real`` (default ../shared/data/realsense_room when present; "" to skip) also times the first
``--real-frames`` real 640x360 frames of that recording, decoded first, with its gyro as the prior.
Mean, median and 95th percentile ms per frame: the mean and the tail, not the median, decide
whether the VO keeps up with the camera.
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


REALSENSE = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "realsense_room"


def time_frames(vo: VisualOdometry, frames: list, label: str) -> None:
    """Every frame through ``vo``; prints fps, mean / median / p95 ms and the stages."""
    per_stage = {s: [] for s in STAGES}
    wall = []
    ok = kf = 0
    for t_s, img in frames:
        t = time.perf_counter()
        r = vo.process(t_s, img)
        wall.append((time.perf_counter() - t) * 1e3)
        ok += r.state == TrackingState.OK
        kf += r.is_keyframe
        for s in STAGES:
            per_stage[s].append(r.timings_ms.get(s, 0.0))
    wall_a = np.array(wall)
    print(f"{label}: frames {len(frames)}, tracked {ok}, keyframes {kf}")
    print(f"VO: {1e3 / wall_a.mean():.1f} fps (mean {wall_a.mean():.1f} ms, median {np.median(wall_a):.1f} ms, "
          f"p95 {np.percentile(wall_a, 95):.1f} ms per frame)")
    print(f"{'stage':10s} {'mean ms/frame':>14s} {'median ms':>10s} {'share':>7s}")
    for s in STAGES:
        v = np.array(per_stage[s])
        print(f"{s:10s} {v.mean():14.2f} {np.median(v):10.2f} {v.sum() / wall_a.sum():7.1%}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--real", default=str(REALSENSE) if REALSENSE.is_dir() else "")
    ap.add_argument("--real-frames", type=int, default=600)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    cam = default_camera()
    world = make_world(args.seed, n_boxes=25, box_area_m=14, box_height_m=(0.3, 1.5))
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    frames = [(0.05 * i, render_frame(T, cam, world, rng)) for i, T in enumerate(camera_path(args.frames))]
    print(f"render {(time.perf_counter() - t0) / len(frames) * 1e3:.1f} ms/frame (not timed below)")
    time_frames(VisualOdometry(cam), frames, "rendered 752x480")
    if args.real:
        from uavpose.io.asl import read_asl
        from uavpose.vo.gyro import GyroPrior
        ds = read_asl(args.real)
        n = min(args.real_frames, len(ds.images))
        real = [(float(t), cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)) for t, p in zip(ds.images.t_s[:n], ds.images.paths[:n])]
        gyro = GyroPrior(ds.imu.t_s, ds.imu.gyro_rad_s, ds.calib.T_BC)
        time_frames(VisualOdometry(ds.calib.camera, gyro=gyro), real, f"{Path(args.real).name} {real[0][1].shape[1]}x{real[0][1].shape[0]}")


if __name__ == "__main__":
    main()
