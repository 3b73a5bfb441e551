"""Command line: parse, call one library function, print; the project's errors become one line
and a non-zero exit."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
import threading
from pathlib import Path

from .app.options import worker_count
from .errors import ConfigError, UavposeError


def _seed(text: str) -> int:
    """A simulation seed: a non-negative integer (numpy's generators take no negative seed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {value}")
    return value


def _progress(total: int, unit: str):
    """A progress bar on a terminal only: quiet in pipes and CI."""
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, file=sys.stderr, disable=not sys.stderr.isatty() or total <= 1, leave=False)


def cmd_demo(args: argparse.Namespace) -> int:
    from .app.demo import DemoConfig, frontend_demo_config, map_demo_config, run_demo, summary_rows
    from .app.options import seed_list
    from .eval.table2 import format_table2

    seeds = seed_list(args.seed, args.seeds)
    if args.out == "":
        raise UavposeError("--out: an empty path")
    out = Path(args.out) if args.out is not None else None
    if args.vo_frontend and args.slow_error == "map":
        raise ConfigError("demo: --slow-error map is a VO emulator setting; it does not go with --vo-frontend")
    cfg = frontend_demo_config() if args.vo_frontend else map_demo_config() if args.slow_error == "map" else DemoConfig()
    with _progress(len(seeds), "seeds") as bar:
        result = run_demo(seeds, out, cfg, progress=lambda _s: bar.update(1), overwrite=args.overwrite,
                          workers=args.workers)
    m = result.get("mean", result)
    title = f"paper-outdoor, seed {seeds[0]}" if len(seeds) == 1 else f"paper-outdoor, mean over seeds {seeds[0]}-{seeds[-1]}"
    vo_label = "VO front end (uavpose.vo on rendered frames)" if args.vo_frontend else "VO emulator"
    print(f"Table 2 ({title}, {vo_label}): Max / Std / RMSE; ours beside the paper's")
    print(format_table2(summary_rows(result)))
    sc = m["scale"]
    print(f"scale: {sc['estimate']:.3f} +- {sc['sigma']:.3f} (truth {sc['truth']}); output rate {m['rate_hz']:.1f} Hz")
    if "mean" in result:  # counts of seeds
        n_seeds, late, never = len(seeds), int(sc["accepted_wide"]), int(sc["not_accepted"])
    else:
        n_seeds, late, never = 1, int(bool(sc.get("accepted_wide"))), int(not sc.get("accepted", True))
    if late:
        print(f"scale accepted once the climb was over, its sigma above scale.max_rel_sigma: {late} of {n_seeds} run(s)")
    if never:
        print(f"scale never accepted, the VO not fused (INS alone): {never} of {n_seeds} run(s)")
    fe = m.get("vo_frontend")
    if fe:
        counts = f", frames {fe['frames']}, tracked {fe['tracked']}, segments {fe['segments']}" if "frames" in fe else ""
        print(f"VO alone (Sim(3)-aligned): ATE {fe['ate_sim3_m']:.3f} m over {fe['path_m']:.1f} m = "
              f"{fe['ate_percent']:.2f} % of the path{counts}; VO {fe['fps']:.1f} fps")
    if out:
        where = f"{out}/report.html and the run files" if len(seeds) == 1 else f"{out}/seed_NN/ per seed and {out}/metrics.json (per seed and mean)"
        print(f"wrote {where}")
    c = m.get("consistency")
    if c and "runs" in c.get("pose_nees", {}):
        pn, sn = c["pose_nees"], c["state_nees"]
        print(f"consistency over {pn['runs']} seeds: their average NEES inside its 95 % chi-square interval at "
              f"{100 * pn['fraction_inside']:.0f} % (pose) and {100 * sn['fraction_inside']:.0f} % (full state) of {pn['times']} times")
        for kind, row in c["nis"].items():
            inside = "inside" if row["mean_inside"] else "outside"
            runs = row.get("over_runs")
            at = f"; the seeds' average inside at {100 * runs['fraction_inside']:.1f} % of {runs['times']} times" if runs else ""
            print(f"  NIS {kind}: {row['mean_nis']:.3f} over {row['accepted']} accepted updates, {inside} "
                  f"[{row['bounds'][0]:.3f}, {row['bounds'][1]:.3f}]{at}")
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    from .io.output_folder import check_output_path
    from .sim.scenarios import default_config, simulate

    default_config(args.scenario)  # an unknown scenario, and --out, refused before the simulation
    check_output_path(args.out, (), args.overwrite)
    ds = simulate(args.scenario, args.seed)
    if args.images:
        from .sim.frontend_loop import write_asl_with_images

        n = write_asl_with_images(ds, Path(args.out), overwrite=args.overwrite)
        print(f"wrote {args.out}/mav0 ({n['imu']} IMU samples, {n['vo']} VO poses, {n['frames']} rendered frames in cam0)")
        return 0
    from .io.asl import write_asl

    write_asl(ds, Path(args.out), overwrite=args.overwrite)
    print(f"wrote {args.out}/mav0 ({len(ds.imu)} IMU samples, {len(ds.vo) if ds.vo else 0} VO poses)")
    return 0


def cmd_vo(args: argparse.Namespace) -> int:
    from .vo import run_vo_folder

    if args.intrinsics is not None and len(args.intrinsics) not in (4, 8):
        raise UavposeError(f"--intrinsics: expected FX FY CX CY [K1 K2 P1 P2], got {len(args.intrinsics)} numbers")
    if args.intrinsics is not None and not (all(math.isfinite(v) for v in args.intrinsics)
                                            and min(args.intrinsics[:2]) > 0 and min(args.intrinsics[2:4]) >= 0):
        raise UavposeError(f"--intrinsics: FX FY must be finite and positive, CX CY finite and >= 0, the "
                           f"distortion finite; got {' '.join(map(str, args.intrinsics))}")
    intr = args.camera if args.camera else (tuple(args.intrinsics) if args.intrinsics else None)
    s = run_vo_folder(args.input, Path(args.out), intrinsics=intr, times=args.times, overwrite=args.overwrite)
    ms = s["ms_total_mean"]
    print(f"frames read {s['frames_read']}, tracked {s['tracked']}, lost {s['lost']}, "
          f"not initialized {s['not_initialized']}, segments {s['segments']}")
    print(f"{1e3 / ms if ms > 0 else 0.0:.1f} fps (mean {ms:.1f} ms, median {s['ms_total_median']:.1f} ms per frame)")
    print(f"wrote {args.out}/vo.tum, vo_summary.json")
    return 0


def cmd_eval(args: argparse.Namespace) -> int:
    from .app.options import check_output_file, finite_option

    if args.labels and len(args.labels) != len(args.est):
        raise UavposeError(f"--labels: {len(args.labels)} labels for {len(args.est)} estimates")
    finite_option("--max-gap", args.max_gap, positive=True)
    finite_option("--offset", args.offset)
    if args.json is not None:
        check_output_file("--json", args.json, [*args.est, args.gt] + ([args.camera] if args.camera else []))
    if args.attitude_only:
        return _eval_attitude(args)
    if args.remove_yaw_offset:
        raise UavposeError("--remove-yaw-offset goes with --attitude-only")
    from .eval.compare import compare, format_comparison
    from .app.run import read_camera_extrinsic

    T_BC = None if args.camera is None else read_camera_extrinsic(args.camera)
    result = compare(args.est, args.gt, align=args.align, labels=args.labels, max_gap_s=args.max_gap, offset_s=args.offset,
                     T_BC=T_BC)
    return _print_and_save(format_comparison(result), result, args.json)


def _eval_attitude(args: argparse.Namespace) -> int:
    from .eval.attitude import compare_attitude, format_attitude

    if args.camera is not None:
        raise UavposeError("--camera does not go with --attitude-only")
    result = compare_attitude(args.est, args.gt, labels=args.labels, max_gap_s=args.max_gap, offset_s=args.offset,
                              remove_yaw_offset=args.remove_yaw_offset)
    return _print_and_save(format_attitude(result), result, args.json)


def _print_and_save(text: str, result: dict, json_path: str | None) -> int:
    """An eval's table on stdout and, with ``--json``, its result written atomically."""
    import json

    from .io.atomic import atomic_write_text

    print(text)
    if json_path:
        atomic_write_text(json_path, json.dumps(result, indent=2))
        print(f"wrote {json_path}")
    return 0


def cmd_export_reference(args: argparse.Namespace) -> int:
    from .app.export_reference import export_reference

    s = export_reference(args.log, Path(args.out), overwrite=args.overwrite)
    for name, f in s["files"].items():
        print(f"{name}: {f['poses']} poses at {f['rate_hz']:.1f} Hz from {f['topics']}")
    for why in s["not_written"]:
        print(f"not written: {why}")
    y = s["yaw_reference"]
    wmm = f"; WMM at the first GPS fix: {y['wmm_declination_deg']:+.2f} deg" if y.get("wmm_declination_deg") is not None else ""
    decl = y["px4_EKF2_MAG_DECL_deg"]
    print(f"PX4's yaw: true north (EKF2_MAG_DECL {'n/a' if decl is None else f'{decl:+.2f} deg'}{wmm})")
    print(f"wrote {args.out}/{', '.join(s['files'])}, reference.json")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from .eval.report import write_report

    print(f"wrote {write_report(args.run_dir)}")
    return 0


def cmd_augment(args: argparse.Namespace) -> int:
    from .app.augment import augment

    if not (args.range or args.mag):
        raise UavposeError("augment: give --range and/or --mag")
    s = augment(args.input, Path(args.out), range=args.range, mag=args.mag, seed=args.seed, gt=args.gt,
                overwrite=args.overwrite)
    print(f"wrote {args.out}/mav0 with {s['SIMULATED']} (from the ground truth; seed {args.seed})")
    return 0


OVERWRITE_HELP = "replace an existing output folder (only one uavpose wrote)"


def _add_demo(sub) -> None:
    d = sub.add_parser("demo", help="simulate the paper's outdoor flight, fuse it, print Table 2")
    g = d.add_mutually_exclusive_group()
    g.add_argument("--seed", type=_seed, default=0)
    g.add_argument("--seeds", help="a range of seeds A-B; prints the mean")
    d.add_argument("--out", help="output folder (trajectory.tum, metrics.json, config.yaml)")
    d.add_argument("--vo-frontend", action="store_true",
                   help="render frames along the flight and run uavpose's VO on them instead of the VO emulator (minutes)")
    d.add_argument("--slow-error", default="camera", choices=("camera", "map"),
                   help="the VO emulator's errors: the slow error turning with the camera (default), or 'map': "
                        "built up in the map and a smooth along-track error, the filter told so (the matched "
                        "model of the consistency check)")
    d.add_argument("--workers", type=worker_count,
                   help="processes for several seeds, each seed whole in one (default: this machine's cores; the front end: 1)")
    d.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    d.set_defaults(func=cmd_demo)


def _add_simulate(sub) -> None:
    s = sub.add_parser("simulate", help="write a simulated recording in the EuRoC ASL layout")
    s.add_argument("scenario", help="scenario name, e.g. paper-outdoor")
    s.add_argument("--seed", type=_seed, default=0)
    s.add_argument("--out", required=True, help="output folder (DIR/mav0/...)")
    s.add_argument("--images", action="store_true", help="also render grey camera frames into cam0/ (25 Hz, 752x480 PNG)")
    s.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    s.set_defaults(func=cmd_simulate)


def _add_vo(sub) -> None:
    v = sub.add_parser("vo", help="monocular visual odometry alone on an ASL folder (cam0) or a folder of images")
    v.add_argument("input", help="ASL folder (mav0/cam0) or a folder of images sorted by name")
    v.add_argument("--out", required=True, help="output folder (vo.tum, vo_summary.json)")
    cg = v.add_mutually_exclusive_group()
    cg.add_argument("--camera", help="camera calibration: an ASL/Kalibr sensor.yaml or a KITTI calib.txt")
    cg.add_argument("--intrinsics", nargs="+", type=float, metavar="V",
                    help="FX FY CX CY [K1 K2 P1 P2] (pinhole, radial-tangential)")
    v.add_argument("--times", help="frame times, seconds per line (else data.csv, times.txt or numeric file names)")
    v.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    v.set_defaults(func=cmd_vo)


def _add_augment(sub) -> None:
    a = sub.add_parser("augment", help="add SIMULATED range/magnetometer streams to a recording from its truth")
    a.add_argument("input", help="ASL folder, ROS bag or ULog with ground truth (or --gt)")
    a.add_argument("--out", required=True, help="output ASL folder (DIR/mav0/...)")
    a.add_argument("--range", action="store_true", help="add a simulated downward range sensor (range0)")
    a.add_argument("--mag", action="store_true", help="add a simulated magnetometer (mag0)")
    a.add_argument("--gt", help="ground truth file when the recording has none")
    a.add_argument("--seed", type=_seed, default=0)
    a.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    a.set_defaults(func=cmd_augment)


def _add_eval(sub) -> None:
    e = sub.add_parser("eval", help="compare trajectories with ground truth: ATE, RPE, Table 2")
    e.add_argument("est", nargs="+", help="estimated trajectories (TUM, EuRoC csv, KITTI, ORB-SLAM3)")
    e.add_argument("--gt", required=True, help="ground-truth trajectory")
    e.add_argument("--align", default="se3", choices=["se3", "sim3", "posyaw", "origin", "none"])
    e.add_argument("--labels", nargs="+", help="one label per estimate")
    e.add_argument("--max-gap", type=float, default=0.01, help="association: largest time gap [s]")
    e.add_argument("--offset", type=float, default=0.0, help="association: time offset added to the estimate [s]")
    e.add_argument("--json", help="also write the result as JSON")
    e.add_argument("--camera", metavar="CALIB", help="the estimates are camera poses (a VO's output): the ground truth "
                   "is moved to the camera by T_BC from CALIB (Kalibr camchain yaml, or an ASL folder with cam0/sensor.yaml)")
    e.add_argument("--attitude-only", action="store_true", help="compare attitude alone (roll, pitch, yaw, rotation "
                   "angle), no alignment (--align does not apply): for a flight controller's attitude or a reference that stays still")
    e.add_argument("--remove-yaw-offset", action="store_true", help="with --attitude-only: remove and report a "
                   "constant yaw offset (the circular mean of the yaw differences)")
    e.set_defaults(func=cmd_eval)


def _add_export_reference(sub) -> None:
    x = sub.add_parser("export-reference", help="write PX4's own estimate and GPS of a ULog as TUM in uavpose's frames")
    x.add_argument("log", help="PX4 .ulg")
    x.add_argument("--out", required=True, help="output folder (attitude.tum, pose.tum, gps.tum, reference.json)")
    x.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    x.set_defaults(func=cmd_export_reference)


def _add_report(sub) -> None:
    r = sub.add_parser("report", help="write RUN_DIR/report.html from a run folder")
    r.add_argument("run_dir")
    r.set_defaults(func=cmd_report)


def build_parser(parser_class: type[argparse.ArgumentParser] = argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The parser of every subcommand; ``parser_class`` (an ArgumentParser subclass, the
    subcommands' too) lets a test read the options off as they are added."""
    p = parser_class(prog="uavpose", description="UAV pose from IMU, magnetometer, monocular VO and a range sensor")
    p.add_argument("-v", "--verbose", action="store_true", help="log warnings and progress")
    sub = p.add_subparsers(dest="command", required=True)
    from .app.batch_cli import add_batch
    from .app.live_cli import add_live, add_replay_mavlink
    from .app.run_cli import add_run

    for add in (_add_demo, _add_simulate, _add_vo, add_run, _add_augment, _add_eval, _add_export_reference, _add_report,
                add_batch, add_live, add_replay_mavlink):
        add(sub)
    return p


def _terminate(signum: int, _frame) -> None:
    """SIGTERM ends a command as Ctrl-C does: what it was writing is removed, earlier results stay."""
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    reconfigure = getattr(sys.stdout, "reconfigure", None)
    if reconfigure is not None and getattr(sys.stdout, "errors", None) == "strict":
        reconfigure(errors="surrogateescape")  # a file name that is not UTF-8 prints as its bytes, not a traceback
    args = build_parser().parse_args(argv)
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminate)
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="uavpose: %(message)s")
    try:
        return int(args.func(args))
    except UavposeError as e:
        print(f"uavpose: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:  # the environment: a full disk, a folder where a file was meant, permissions
        where = f"{e.filename}: " if e.filename else ""
        print(f"uavpose: error: {where}{e.strerror or e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("uavpose: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
