"""``uavpose live`` fed by ``uavpose replay-mavlink`` on loopback UDP, as real processes: latency from
an IMU message's arrival to the ODOMETRY that includes it (p50, p99) and CPU seconds of the live
process per second of flight, at 1x and 10x (issue 17). The flight is the simulated paper-outdoor
flight, its first ``--duration`` seconds (alignment 6 s, the scale by about 11 s, fusion after).

    PYTHONPATH=src python benchmarks/live_latency.py [--duration 40] [--speeds 1 10]

Rows: the output mode (``--now``: the state propagated to the newest IMU sample; ``fused``: the
fused state, ``--lag`` older by construction) at each speed. Figures on a loaded machine are
noisy: say the machine's load with them.
"""

from __future__ import annotations

import argparse
import os
import re
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"
ENV = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def _ports(n):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    out = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return out


def one(root: Path, speed: float, duration: float, now: bool) -> dict:
    fc, vo = _ports(2)
    cmd = [sys.executable, "-m", "uavpose.cli"]
    live = subprocess.Popen(cmd + ["live", "--mavlink", f"udpin:127.0.0.1:{fc}", "--vo-in", f"udpin:127.0.0.1:{vo}",
                                   "--calib", "rec", "--idle-exit", "2", "--log", f"log-{speed}-{now}.tlog",
                                   "--lag", str(max(0.1, 0.1 * speed))] + (["--now"] if now else []),
                            cwd=root, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(8.0)  # its imports
    replay = subprocess.run(cmd + ["replay-mavlink", "sim:paper-outdoor", "--to", f"udpout:127.0.0.1:{fc}", "--vo-to",
                                   f"udpout:127.0.0.1:{vo}", "--speed", str(speed), "--duration", str(duration)],
                            cwd=root, env=ENV, capture_output=True, text=True)
    out, err = live.communicate(timeout=600)
    m = re.search(r"sent (\d+) .*p50 ([\d.na]+) ms, p99 ([\d.na]+) ms; cpu ([\d.]+) s for ([\d.]+) s", out)
    if replay.returncode or live.returncode or m is None:
        raise SystemExit(f"failed: {replay.stderr[-500:]} {err[-1500:]} {out}")
    sent, p50, p99, cpu, flight = m.groups()
    return {"speed": speed, "mode": "now" if now else "fused", "sent": int(sent), "p50_ms": float(p50),
            "p99_ms": float(p99), "cpu_per_flight_s": float(cpu) / float(flight), "cpu_per_wall_s": float(cpu) * speed / float(flight)}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--speeds", type=float, nargs="+", default=[1.0, 10.0])
    args = ap.parse_args()
    from uavpose.io import write_asl
    from uavpose.sim.scenarios import simulate

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        write_asl(simulate("paper-outdoor", 0), root / "rec")  # the calibration live reads (--calib)
        print(f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores; paper-outdoor, first {args.duration:g} s")
        print(f"{'speed':>6} {'mode':>6} {'sent':>6} {'p50 ms':>9} {'p99 ms':>9} {'CPU s / s flight':>17} {'core share':>11}")
        for speed in args.speeds:
            for now in (True, False):
                r = one(root, speed, args.duration, now)
                print(f"{r['speed']:>5g}x {r['mode']:>6} {r['sent']:>6} {r['p50_ms']:>9.2f} {r['p99_ms']:>9.2f} "
                      f"{r['cpu_per_flight_s']:>17.3f} {100 * r['cpu_per_wall_s']:>10.1f}%", flush=True)


if __name__ == "__main__":
    main()
