"""The VO on a real recording (default ../shared/data/realsense_room) checked against its gyro.

Usage: python benchmarks/vo_real_rotation.py [--data PATH] [--frames N] [--no-prior] [--offset S]
Runs uavpose.vo on the recording's cam0 frames (with the gyro as the rotation prior unless
``--no-prior``; at ``--offset`` [s], the filter's t_d (the frame stamped t shows IMU time t + t_d), default -55 ms, the offset
estimate_time_offset found on realsense_room), then prints frames tracked, segments, the first
tracked frame's time after the first frame, ms per frame (mean, median, p95), and
:func:`uavpose.eval.rotation_check.estimate_time_offset` over 1 s windows (issue 15's Done-when:
median <= 0.4 deg, p95 <= 1.5 deg). A script, not a test.
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402

from uavpose.eval.rotation_check import estimate_time_offset  # noqa: E402
from uavpose.io.asl import read_asl  # noqa: E402
from uavpose.vo.gyro import GyroPrior  # noqa: E402
from uavpose.vo.images import vo_from_images  # noqa: E402

DEFAULT = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "realsense_room"


def run(ds, frames: int | None, prior: bool, offset: float) -> tuple:
    images = ds.images
    if frames:
        images = dataclasses.replace(images, t_s=images.t_s[:frames], paths=images.paths[:frames])
    gyro = GyroPrior(ds.imu.t_s, ds.imu.gyro_rad_s, ds.calib.T_BC, offset) if prior else None
    stream, summary = vo_from_images(images, ds.calib.camera, gyro=gyro)
    _, rot = estimate_time_offset(stream.t_s, stream.q_VC, stream.segment, ds.imu.t_s, ds.imu.gyro_rad_s,
                                  ds.calib.T_BC)
    return stream, summary, rot, images


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(DEFAULT))
    ap.add_argument("--frames", type=int, default=0)
    ap.add_argument("--no-prior", action="store_true")
    ap.add_argument("--offset", type=float, default=-0.055, help="t_d [s] for the prior (docs/design.md 3.9)")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    ds = read_asl(args.data)
    stream, s, rot, images = run(ds, args.frames or None, not args.no_prior, args.offset)
    n = s["frames_read"]
    first = float(stream.t_s[0] - images.t_s[0]) if len(stream) else float("nan")
    print(f"{args.data}: prior {'off' if args.no_prior else f'on (offset {args.offset * 1e3:.0f} ms)'}")
    print(f"frames {n}, tracked {s['tracked']} ({100 * s['tracked'] / max(n, 1):.1f} %), segments {s['segments']}, "
          f"first tracked {first:.2f} s after the first frame")
    print(f"ms per frame: mean {s['ms_total_mean']:.1f}, median {s['ms_total_median']:.1f}, p95 {s['ms_total_p95']:.1f}")
    print(f"VO vs gyro over 1 s: offset {rot['time_offset_s'] * 1e3:.0f} ms, windows {rot['windows']}, "
          f"median {rot['median_deg']:.3f} deg, p95 {rot['p95_deg']:.3f} deg, mean rotation {rot['gyro_rotation_mean_deg']:.2f} deg")


if __name__ == "__main__":
    main()
