"""``uavpose replay-mavlink`` and ``uavpose live`` as real processes on loopback UDP (issue 17's
Done-when): the ODOMETRY received back against the offline ``uavpose run`` of the same data,
losses and reordering, SIGINT and SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from uavpose import cli
from uavpose.app.replay_mavlink import flight_messages, pack
from uavpose.config import VisionConfig
from uavpose.dataset import Dataset, ImuStream, MagStream, RangeStream, VoStream
from uavpose.eval.alignment import umeyama
from uavpose.io import write_asl
from uavpose.io.mavlink import decode, mavlink_module, mavutil, pose_from_odometry
from uavpose.io.trajectory import read_trajectory
from uavpose.sim.scenarios import simulate

SRC = Path(__file__).resolve().parents[2] / "src"
ENV = {**os.environ, "PYTHONPATH": f"{SRC}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}


def _ports(n):
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


class Proc:
    """A ``uavpose`` subcommand as a process; its stderr lines collected."""

    def __init__(self, *args, cwd):
        self.p = subprocess.Popen([sys.executable, "-m", "uavpose.cli", *args], cwd=cwd, env=ENV, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        self.err: list[str] = []
        self.t = threading.Thread(target=lambda: self.err.extend(self.p.stderr), daemon=True)
        self.t.start()

    def wait_for(self, text, timeout_s=120.0):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if any(text in line for line in self.err):
                return
            if self.p.poll() is not None:
                break
            time.sleep(0.05)
        raise AssertionError(f"no {text!r} from the process: {''.join(self.err)[-2000:]}")

    def finish(self, timeout_s=300.0):
        out = self.p.stdout.read()
        rc = self.p.wait(timeout_s)
        self.t.join(5)
        return rc, out, "".join(self.err)


def received_dataset(ds: Dataset) -> Dataset:
    """``ds`` as the wire carries it (float32, whole microseconds, range in centimetres): the
    samples a receiver decodes, as a Dataset for the offline run."""
    parser = mavlink_module().MAVLink(None)
    by = {"imu": [], "mag": [], "range": [], "vo": []}
    for p in pack(flight_messages(ds, vo_channel="fc")):
        for m in parser.parse_buffer(p.buf) or []:
            for s in decode(m):
                if s.kind in by:
                    by[s.kind].append(s)
    srt = {k: sorted(v, key=lambda s: s.t_s) for k, v in by.items()}
    t = lambda k: np.array([s.t_s for s in srt[k]])  # noqa: E731
    a = lambda k: np.array([s.a for s in srt[k]])  # noqa: E731
    return Dataset(imu=ImuStream(t("imu"), a("imu"), np.array([s.b for s in srt["imu"]])), calib=ds.calib,
                   mag=MagStream(t("mag"), a("mag")), range=RangeStream(t("range"), a("range")[:, 0]),
                   vo=VoStream(t("vo"), a("vo"), np.array([s.b for s in srt["vo"]]), np.array([s.segment for s in srt["vo"]])),
                   truth=ds.truth, name="received")


def odometry(tlog: Path) -> list:
    conn = mavutil().mavlink_connection(str(tlog))
    out = []
    while (m := conn.recv_match(type="ODOMETRY")) is not None:
        out.append(m)
    return out


def rms_vs(traj, msgs, offset_s):
    """RMS position [m] and attitude [deg] of ODOMETRY ``msgs`` against ``traj`` at the same IMU stamps."""
    poses = [pose_from_odometry(m) for m in msgs]
    t = np.array([p[0] for p in poses]) - offset_s
    t_traj = traj.t0_ns * 1e-9 + traj.t_s  # the file's absolute seconds (the autopilot's clock here)
    i = np.clip(np.searchsorted(t_traj, t), 1, len(t_traj) - 1)
    i = np.where(np.abs(t_traj[i - 1] - t) < np.abs(t_traj[i] - t), i - 1, i)
    assert np.abs(t_traj[i] - t).max() < 2.5e-3  # on the IMU grid
    dp = np.linalg.norm(traj.p[i] - np.array([p[1] for p in poses]), axis=1)
    dots = np.abs(np.sum(traj.q_wxyz[i] * np.array([p[2] for p in poses]), axis=1))
    ang = np.degrees(2 * np.arccos(np.clip(dots, 0, 1)))
    return float(np.sqrt(np.mean(dp ** 2))), float(np.sqrt(np.mean(ang ** 2)))


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """The simulated paper-outdoor flight as received over MAVLink, in an ASL folder (the offline run's
    input), and the config both runs take: the VO's noise, which its sender knows (the emulator's,
    the filter's defaults; without it a recording gets the real-recording defaults, 0.1 m and 1 deg)."""
    root = tmp_path_factory.mktemp("live")
    ds = simulate("paper-outdoor", 0)
    write_asl(received_dataset(ds), root / "rec")
    v = VisionConfig()
    (root / "vo.yaml").write_text(f"vision:\n  sigma_p_m: {v.sigma_p_m!r}\n  sigma_theta_rad: {v.sigma_theta_rad!r}\n")
    return root, ds


@pytest.mark.slow
def test_live_matches_the_offline_run_at_1x_and_sigint_writes_a_run_folder(recording):
    root, _ = recording
    fc, vo = _ports(2)
    live = Proc("live", "--mavlink", f"udpin:127.0.0.1:{fc}", "--vo-in", f"udpin:127.0.0.1:{vo}", "--calib", "rec",
                "--out", "live1", "--stamp", "autopilot", "--config", "vo.yaml", cwd=root)  # at exact stamps
    offline = Proc("run", "rec", "--causal", "--out", "offline", "--config", "vo.yaml", cwd=root)  # meanwhile: the 1x flight is mostly idle
    live.wait_for("listening on")
    replay = Proc("replay-mavlink", "rec", "--to", f"udpout:127.0.0.1:{fc}", "--vo-to", f"udpout:127.0.0.1:{vo}",
                  "--record", "back.tlog", "--linger", "5", cwd=root)  # the whole flight
    assert replay.finish()[0] == 0
    live.p.send_signal(signal.SIGINT)
    rc, out, err = live.finish()
    assert rc == 0, err
    assert offline.finish()[0] == 0
    run = root / "live1"
    for name in ("trajectory.tum", "states.csv", "summary.json", "config.yaml", "report.html", "innovations.csv",
                 "messages.tlog", ".uavpose-output"):
        assert (run / name).is_file(), name
    summary = json.loads((run / "summary.json").read_text())
    assert summary["report"] == "report.html" and summary["live"]["phase_at_end"] == "fuse"
    msgs = odometry(root / "back.tlog")
    assert len(msgs) > 300 and all(m.frame_id == 20 and m.child_frame_id == 12 for m in msgs)
    pos, att = rms_vs(read_trajectory(root / "offline" / "trajectory.tum"), msgs, 0.0)
    print(f"live vs offline run at 1x: {len(msgs)} ODOMETRY, RMS {1e3 * pos:.4f} mm, {att:.6f} deg; "
          f"latency {summary['live']['latency_imu_to_output']}")
    assert pos <= 0.01 and att <= 0.05
    assert cli.main(["report", str(run)]) == 0


def _ate(t_s, p_WB, truth):
    i = np.searchsorted(truth.t_s, np.asarray(t_s) - 1e-7)
    R, tr, _ = umeyama(np.asarray(p_WB), truth.p_WB[i], with_scale=False)
    return float(np.sqrt(np.mean(np.sum((truth.p_WB[i] - (np.asarray(p_WB) @ R.T + tr)) ** 2, axis=1))))


@pytest.fixture(scope="module")
def lossy_10x(recording):
    """The lossless run is the session in-process on the same samples (test_live_session: the
    same code without sockets); the lossy one two real processes at 10x with 5 % loss and 5 %
    reordering (seeded)."""
    from test_live_session import feed, wire_samples

    from uavpose.app.live_session import LiveOptions

    root, ds = recording
    _, clean = feed(ds.calib, wire_samples(received_dataset(ds)), LiveOptions(lag_s=1.0, config_path=str(root / "vo.yaml")))
    fc, vo = _ports(2)
    live = Proc("live", "--mavlink", f"udpin:127.0.0.1:{fc}", "--vo-in", f"udpin:127.0.0.1:{vo}", "--calib", "rec",
                "--out", "lossy", "--lag", "1.0", "--stamp", "autopilot", "--idle-exit", "1.5", "--config", "vo.yaml",
                cwd=root)
    live.wait_for("listening on")
    replay = Proc("replay-mavlink", "rec", "--to", f"udpout:127.0.0.1:{fc}", "--vo-to", f"udpout:127.0.0.1:{vo}",
                  "--speed", "10", "--loss", "0.05", "--reorder", "0.05", "--seed", "3", "--record", "lossy.tlog",
                  "--linger", "30", cwd=root)  # live may fall behind at 10x on a loaded machine
    rc_r, out_r, _ = replay.finish()
    rc, _, err = live.finish()
    return {"root": root, "ds": ds, "clean": clean, "rc": (rc_r, rc), "err": err, "replay_out": out_r}


@pytest.mark.slow
def test_five_percent_loss_with_reordering_at_10x_is_counted(lossy_10x):
    assert lossy_10x["rc"] == (0, 0), lossy_10x["err"]  # no crash
    links = json.loads((lossy_10x["root"] / "lossy" / "summary.json").read_text())["live"]["links"]
    dropped = int(lossy_10x["replay_out"].split("dropped ")[1].split(",")[0])
    assert dropped > 100
    assert links["mavlink"]["lost"] + links["vo_in"]["lost"] == dropped  # every loss counted
    assert links["mavlink"]["reordered"] > 0


@pytest.mark.slow
def test_five_percent_loss_with_reordering_at_10x_keeps_the_accuracy(lossy_10x):
    """ATE within 20 % of the lossless session's. Measured: 0.6736 m against 0.6647 m (+1.3 %); other
    seeds of the loss (5, 7; not asserted) 0.6701 m and 0.6721 m."""
    root, ds, clean = lossy_10x["root"], lossy_10x["ds"], lossy_10x["clean"]
    assert lossy_10x["rc"] == (0, 0), lossy_10x["err"]
    # the session's fused trajectory (its run folder; the ODOMETRY it sent in the 1x test): at 10x on a
    # loaded machine live may fall further behind than the replayer waits for what comes back
    traj = read_trajectory(root / "lossy" / "trajectory.tum")
    t_traj = traj.t0_ns * 1e-9 + traj.t_s
    keep = (t_traj >= clean[0].t_s) & (np.abs(t_traj / 0.02 - np.round(t_traj / 0.02)) < 1e-3)  # the sent span, at 50 Hz
    ate_lossy = _ate(t_traj[keep], traj.p[keep], ds.truth)
    ate_clean = _ate([p.t_s for p in clean], [p.p_WB for p in clean], ds.truth)
    print(f"10x: ATE lossless {ate_clean:.4f} m, lossy {ate_lossy:.4f} m")
    assert ate_lossy <= 1.2 * ate_clean


@pytest.mark.slow
def test_sigkill_leaves_no_run_folder_and_a_readable_log(recording):
    root, _ = recording
    fc, vo = _ports(2)
    live = Proc("live", "--mavlink", f"udpin:127.0.0.1:{fc}", "--vo-in", f"udpin:127.0.0.1:{vo}", "--calib", "rec",
                "--out", "killed", "--log", "killed.tlog", cwd=root)
    live.wait_for("listening on")
    replay = Proc("replay-mavlink", "rec", "--to", f"udpout:127.0.0.1:{fc}", "--vo-to", f"udpout:127.0.0.1:{vo}",
                  "--speed", "5", cwd=root)
    live.wait_for("phase scale")
    live.p.send_signal(signal.SIGKILL)
    live.finish()
    replay.p.kill()
    replay.finish()
    assert not (root / "killed").exists()
    assert not [p for p in root.iterdir() if p.name.startswith(".killed")]
    conn = mavutil().mavlink_connection(str(root / "killed.tlog"))
    kinds = {}
    while (m := conn.recv_msg()) is not None:
        kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
    assert kinds.get("HIGHRES_IMU", 0) > 1200 and kinds.get("BAD_DATA", 0) <= 1  # at most the record cut by the kill
