"""The ``uavpose live`` and ``uavpose replay-mavlink`` subcommands: their arguments, the checks made
before anything is opened, and the commands (call the library, print). Registered by :mod:`uavpose.cli`."""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

from ..errors import InputError, UavposeError

OVERWRITE_HELP = "replace an existing output folder (only one uavpose wrote)"


def _finite(flag: str, value: float | None, lo: float, hi: float, lo_open: bool = False) -> None:
    if value is None:
        return
    if not (math.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi):
        raise UavposeError(f"{flag}: expected a number {'>' if lo_open else '>='} {lo:g} and <= {hi:g}, got {value}")


def _int_in(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number {lo}-{hi}, got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected a whole number {lo}-{hi}, got {v}")
        return v
    return parse


def add_live(sub) -> None:
    p = sub.add_parser("live", help="run on a companion computer: sensors from the flight controller over MAVLink, "
                       "the pose back as external vision (ODOMETRY)")
    p.add_argument("--mavlink", required=True, metavar="URL",
                   help="the flight controller: udpin:0.0.0.0:14540, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyACM0,921600")
    p.add_argument("--vo-in", metavar="URL", help="another process's VO as MAVLink ODOMETRY (camera pose in its own frame)")
    p.add_argument("--out", help="run folder written at the end (SIGINT/SIGTERM), as `uavpose run` writes it")
    p.add_argument("--config", help="estimator config YAML (missing keys keep their defaults)")
    p.add_argument("--calib", help="an ASL folder whose sensor.yaml files give the calibration (T_BC, T_BR, IMU noise)")
    p.add_argument("--log", help="the message log (.tlog; default: beside --out, else in the current folder)")
    p.add_argument("--rate", type=float, default=50.0, metavar="HZ", help="ODOMETRY rate (default 50)")
    p.add_argument("--output", default="odometry", choices=("odometry", "vision-position"),
                   help="ODOMETRY (PX4) or VISION_POSITION_ESTIMATE (ArduPilot VISO_TYPE=1, older PX4)")
    p.add_argument("--lag", type=float, default=0.1, metavar="S",
                   help="the output runs this far behind the newest IMU sample: what arrives within it is fused "
                   "before the output passes it (later, within the horizon, by a rewind)")
    p.add_argument("--now", action="store_true", help="send the state propagated to the newest IMU sample "
                   "(lower latency) instead of the fused state stamped --lag earlier")
    p.add_argument("--stamp", default="companion", choices=("companion", "autopilot"),
                   help="ODOMETRY time_usec on the companion's clock (PX4 maps it by TIMESYNC) or the autopilot's")
    p.add_argument("--system", type=_int_in(1, 255), default=1, help="the autopilot's MAVLink system id (default 1)")
    p.add_argument("--idle-exit", type=float, metavar="S", help="end the session after S seconds without a message")
    p.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
    p.set_defaults(func=cmd_live)


def add_replay_mavlink(sub) -> None:
    p = sub.add_parser("replay-mavlink", help="play a recording (or sim:SCENARIO[:SEED]) as an autopilot sends it over MAVLink")
    p.add_argument("recording", help="ASL folder, ROS bag, ULog, a .tlog (uavpose live's message log) or sim:SCENARIO[:SEED]")
    p.add_argument("--to", required=True, metavar="URL", help="where the autopilot's messages go (udpout:127.0.0.1:14540)")
    p.add_argument("--vo-to", metavar="URL", help="where the VO poses go as ODOMETRY (default: on --to)")
    p.add_argument("--speed", type=float, default=1.0, help="times real time (default 1)")
    p.add_argument("--loss", type=float, default=0.0, help="fraction of packets dropped (heartbeats never)")
    p.add_argument("--duplicate", type=float, default=0.0, help="fraction of packets sent twice")
    p.add_argument("--reorder", type=float, default=0.0, help="fraction of packets delayed by 2-20 ms")
    p.add_argument("--seed", type=_int_in(0, 2**32 - 1), default=0, help="seed of the loss, duplication and reordering")
    p.add_argument("--duration", type=float, metavar="S", help="play only the first S seconds")
    p.add_argument("--vo-loss", type=float, nargs=2, metavar=("T0", "T1"),
                   help="no VO pose in [T0, T1) s, then a new map segment (a forced VO loss)")
    p.add_argument("--record", help="write what comes back (ODOMETRY) as a .tlog")
    p.add_argument("--linger", type=float, default=0.5, metavar="S",
                   help="after the last packet, keep receiving until S seconds pass with nothing coming back")
    p.add_argument("--calib", help="an ASL folder whose sensor.yaml files give the calibration (bags carry none)")
    p.set_defaults(func=cmd_replay_mavlink)


def _new_file(flag: str, path: str, inputs: tuple = ()) -> Path:
    import os

    p = Path(path)
    if path == "" or p.exists() or p.is_symlink():
        raise InputError(f"{flag} {path!r}: exists already (or is empty); choose a new file")
    parent = p.resolve().parent
    while not parent.exists():  # created when the file is
        parent = parent.parent
    if not parent.is_dir() or not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{flag} {path}: {parent} is not a writable folder")
    for i in inputs:
        if i is not None and Path(os.path.realpath(i)) in (p.resolve(), *p.resolve().parents):
            raise InputError(f"{flag} {path}: lies inside the input {i}")
    return p


def live_checks(args: argparse.Namespace):
    """Everything checked before a link is opened; returns (calibration, log path)."""
    from ..config import Config, load_yaml
    from ..dataset import Calibration
    from ..io.mavlink_link import check_url
    from ..io.output_folder import check_output_path

    check_url(args.mavlink, "--mavlink")
    if args.vo_in is not None:
        check_url(args.vo_in, "--vo-in")
        if args.vo_in == args.mavlink:
            raise InputError("--vo-in: the same URL as --mavlink")
    _finite("--rate", args.rate, 0.0, 1000.0, lo_open=True)
    _finite("--lag", args.lag, 0.0, 5.0)
    _finite("--idle-exit", args.idle_exit, 0.0, 1e6, lo_open=True)
    inputs = (args.config, args.calib)
    if args.out is not None:
        if args.out == "":
            raise InputError("--out: an empty path")
        check_output_path(args.out, inputs, args.overwrite)
    if args.config is not None:
        load_yaml(Config, args.config)
    calib = Calibration()
    if args.calib is not None:
        from .run import read_calibration

        calib = read_calibration(args.calib)
    if args.log == "":
        raise InputError("--log: an empty path")
    stamp = time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    log = args.log or (f"{args.out.rstrip('/')}.messages-{stamp}.tlog" if args.out else f"uavpose-live-{stamp}.tlog")
    log_path = _new_file("--log", log, inputs)
    if args.out is not None and Path(args.out).resolve() in log_path.resolve().parents:
        raise InputError(f"--log {log}: lies inside --out {args.out}, which is replaced at the end")
    return calib, log_path


def cmd_live(args: argparse.Namespace) -> int:
    from . import live
    from .live_folder import write_live_folder
    from .live_session import LiveOptions, LiveSession

    calib, log_path = live_checks(args)
    opts = LiveOptions(rate_hz=args.rate, lag_s=args.lag, now=args.now, vo_expected=args.vo_in is not None,
                       config_path=args.config)
    largs = live.LiveArgs(mavlink=args.mavlink, vo_in=args.vo_in, output=args.output, stamp=args.stamp,
                          system=args.system, idle_exit_s=args.idle_exit)
    say = lambda line: print(f"uavpose live: {line}", file=sys.stderr, flush=True)  # noqa: E731
    run = live.run_live(largs, LiveSession(calib, opts), log_path, announce=say)
    say(live.status_line(run))
    lat = live.latency_stats(run.latency_s)
    imu = run.session.buf.imu
    flight_s = imu[-1][0] - imu[0][0] if len(imu) > 1 else 0.0
    nan = float("nan")
    print(f"sent {run.odometry_sent} {args.output} messages; reset_counter {run.session.reset_counter}; "
          f"latency p50 {lat['p50_ms'] if lat['n'] else nan:.2f} ms, p99 {lat['p99_ms'] if lat['n'] else nan:.2f} ms; "
          f"cpu {run.cpu_s:.2f} s for {flight_s:.1f} s of flight; message log {log_path}")
    if args.out is None:
        return 0
    sources = {"input": f"MAVLink {args.mavlink}"} | ({"vo": f"MAVLink ODOMETRY {args.vo_in}"} if args.vo_in else {})
    s = write_live_folder(args.out, run, sources, args.overwrite)
    print(f"wrote {args.out}/trajectory.tum, states.csv, summary.json, config.yaml, messages.tlog"
          + ("" if s.get("report_error") else ", report.html"))
    return 0


def cmd_replay_mavlink(args: argparse.Namespace) -> int:
    from ..io.mavlink_link import check_url
    from .replay_mavlink import replay

    check_url(args.to, "--to")
    if args.vo_to is not None:
        check_url(args.vo_to, "--vo-to")
    _finite("--speed", args.speed, 0.0, 1000.0, lo_open=True)
    for flag, v in (("--loss", args.loss), ("--duplicate", args.duplicate), ("--reorder", args.reorder)):
        _finite(flag, v, 0.0, 0.99)
    _finite("--duration", args.duration, 0.0, 1e7, lo_open=True)
    _finite("--linger", args.linger, 0.0, 3600.0)
    if args.vo_loss is not None and not (all(math.isfinite(v) for v in args.vo_loss) and 0 <= args.vo_loss[0] < args.vo_loss[1]):
        raise UavposeError(f"--vo-loss: need finite 0 <= T0 < T1, got {args.vo_loss[0]} {args.vo_loss[1]}")
    if args.record is not None:
        _new_file("--record", args.record, (args.recording, args.calib))
    s = replay(args.recording, args.to, args.vo_to, args.speed, args.loss, args.duplicate, args.reorder, args.seed,
               args.record, args.duration, tuple(args.vo_loss) if args.vo_loss else None, args.calib, args.linger)
    print(f"sent {s['sent']} packets over {s['flight_s']:.1f} s of flight at {args.speed:g}x: dropped {s['dropped']}, "
          f"duplicated {s['duplicated']}, reordered {s['reordered']}; received back {s['received_back']}"
          + (f", written to {args.record}" if args.record else ""))
    return 0


__all__ = ["add_live", "add_replay_mavlink", "cmd_live", "cmd_replay_mavlink", "live_checks"]
