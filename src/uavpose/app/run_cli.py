"""The ``uavpose run`` subcommand: its arguments and the command (parse, call
:func:`uavpose.app.run.run_recording`, print). Registered by :mod:`uavpose.cli`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .options import add_topic_arguments


def add_run(sub) -> None:
    r = sub.add_parser("run", help="fuse a recording (ASL folder, ROS bag, ULog); write the run folder")
    r.add_argument("input", help="ASL folder, ROS 1 .bag, ROS 2 bag folder or PX4 .ulg")
    r.add_argument("--out", required=True, help="output folder (trajectory.tum, states.csv, summary.json, ...)")
    r.add_argument("--vo", help="external VO trajectory: camera poses in V, any scale (TUM, ORB-SLAM3, KITTI, EuRoC csv)")
    r.add_argument("--vo-format", default="auto", choices=("auto", "tum", "orbslam3", "kitti", "euroc_gt"))
    r.add_argument("--gt", help="ground truth trajectory file (else the recording's own)")
    r.add_argument("--range", help="an ASL range0 folder (data.csv + sensor.yaml) to add")
    r.add_argument("--config", help="estimator config YAML (missing keys keep their defaults)")
    r.add_argument("--calib", help="an ASL folder whose sensor.yaml files give the calibration (bags carry none)")
    r.add_argument("--align-window", nargs=2, type=float, metavar=("T0", "T1"),
                   help="static window for alignment, seconds since the first IMU stamp")
    r.add_argument("--overwrite", action="store_true", help="replace an existing output folder (only one uavpose wrote)")
    r.add_argument("--replay-scale-phase", action="store_true",
                   help="OFFLINE: replace the output before the VO's position was first fused by a second pass "
                        "with the scale then known (flag_replayed); the headline metrics stay the causal run's")
    r.add_argument("--causal", action="store_true", help="the default (kept for old scripts): the causal output only")
    r.add_argument("--declination", type=float, metavar="DEG", help="magnetic declination, east of true north "
                   "positive: the yaw is then true (default: from a ULog's GPS fix and date by the WMM, else magnetic)")
    r.add_argument("--vo-frontend", default="auto", choices=("auto", "on", "off"),
                   help="run uavpose's VO on cam0 and fuse it (auto: when the recording has images and no VO)")
    add_topic_arguments(r)
    r.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    from .options import topic_choices
    from .run import run_recording

    s = run_recording(args.input, Path(args.out), vo=args.vo, gt=args.gt, range_path=args.range,
                      config_path=args.config, align_window=tuple(args.align_window) if args.align_window else None,
                      vo_format=args.vo_format, calib_path=args.calib, overwrite=args.overwrite,
                      replay=args.replay_scale_phase, vo_frontend={"auto": None, "on": True, "off": False}[args.vo_frontend],
                      announce=print, declination_deg=args.declination, **topic_choices(args.topic, args.skip_topic))
    w = s["alignment"]["window_since_first_imu_s"]
    print(f"aligned on [{w[0]:.2f}, {w[1]:.2f}] s since the first IMU stamp; {s['output']['poses']} poses "
          f"at {s['output']['rate_hz']:.1f} Hz")
    sc = s["scale"]
    if sc["estimate"] is not None:
        sig = "n/a" if sc["sigma"] is None else f"{sc['sigma']:.4f}"
        state = "not accepted: the VO was not fused" if not sc["accepted"] else (
            "accepted once the climb was over, sigma above scale.max_rel_sigma" if sc.get("accepted_wide") else "accepted")
        print(f"scale: {sc['estimate']:.4f} +- {sig} from {sc['pairs']} pairs ({state})")
    if (td := s.get("time_offset")) and td["updates"]:  # docs/design.md 3.9
        print(f"time offset t_d: {1e3 * td['estimate_s']:+.1f} +- {1e3 * td['sigma_s']:.1f} ms (a VO pose stamped t shows the body at t + t_d)")
    if "metrics" in s:
        first = s["metrics"].get("ate_se3_rmse_m_first_20s")
        print(f"ATE (SE(3)-aligned, no scale correction, causal): {s['metrics']['ate_se3_rmse_m']:.4f} m"
              + ("" if first is None else f"; over the first 20 s alone: {first:.4f} m"))
        if "ate_se3_rmse_m_offline_replay" in s["metrics"]:
            print(f"ATE of the OFFLINE scale-phase replay: {s['metrics']['ate_se3_rmse_m_offline_replay']:.4f} m")
    if s.get("vo_frontend"):
        f = s["vo_frontend"]
        print(f"VO front end: {f['frames_read']} frames, {f['tracked']} tracked, {f['segments']} segments")
    y = s["yaw_reference"]
    print(f"yaw: {y['north']} north" + (f" (declination {y['declination_deg']:+.2f} deg from {y['source']})"
                                        if y["north"] == "true" else f" ({y['source']})"))
    if y.get("hint"):
        print(f"uavpose: note: {y['hint']}", file=sys.stderr)
    if s["simulated_streams"]:
        print(f"SIMULATED streams: {', '.join(s['simulated_streams'])}")
    for w in s.get("warnings", []):
        print(f"uavpose: warning: {w}", file=sys.stderr)
    written = "trajectory.tum, states.csv, summary.json, config.yaml"
    if s.get("report_error"):
        print(f"uavpose: warning: report.html not written: {s['report_error']}", file=sys.stderr)
    else:
        written += ", report.html"
    print(f"wrote {args.out}/{written}")
    return 0
