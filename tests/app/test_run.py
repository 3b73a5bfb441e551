"""uavpose.app.run / ``uavpose run``: the real EuRoC V1_01 IMU with a synthetic monocular VO and a
SIMULATED range, bags equal to the folder, and bad input at the command line."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from uavpose.align import StaticWindow
from uavpose.app.augment import augment
from uavpose.cli import main
from uavpose.dataset import Calibration, Dataset, ImuStream
from uavpose.eval.run_files import STATE_COLUMNS, read_csv_columns
from uavpose.io import read_asl, read_trajectory, write_asl
from uavpose.io.rosbag_write import write_bag
from uavpose.io.trajectory import Trajectory
from uavpose.io.trajectory import write_tum as write_tum_file
from uavpose.app.run import range_axis_from_gravity, run_recording, vo_from_file

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"
V101 = DATA / "euroc_V1_01"
needs_data = pytest.mark.skipif(not V101.is_dir(), reason=f"real data folder {V101} absent")
VO_FACTOR = 5.0  # the synthetic monocular stand-in: ORB-SLAM2 stereo (metric) divided by this
# Issue 14's bounds for the no-config causal run (measured 0.0454 m and -1.05 %; the defaults were
# chosen on V1_01 with SVO 2.0 / 3 and ICE-BA stereo / 7, never on this case)
ATE_NO_CONFIG_M = 0.07
SCALE_TOL = 0.02

# EuRoC V1_01 settings, each with its reason:
# - static thresholds: the motors run on the ground (accelerometer-norm std 0.2-0.3 m/s^2) and the
#   ADIS16448's gyro bias is ~0.08 rad/s, above the thresholds from the noise densities;
# - b_a prior: the ADIS16448's turn-on bias is larger than the MTi's (vicon2gt: 0.07 m/s^2);
# - scale pairs: V1_01 climbs slowly (0.1-0.3 m/s), so 0.15 m per 0.5 s is rare; 5 cm is kept;
# - vision sigmas: a metric stereo ORB-SLAM2 is ~cm accurate (5 cm, 1 deg).
EUROC_CONFIG = """\
align:
  acc_std_floor_m_s2: 0.35
  gyro_mean_floor_rad_s: 0.12
  initial_ba_sigma_m_s2: 0.1
scale:
  min_dh_m: 0.05
vision:
  sigma_p_m: 0.05
  sigma_theta_rad: 0.01745
"""


@pytest.fixture(scope="module")
def euroc(tmp_path_factory):
    """The augmented V1_01 folder (real IMU, real vicon2gt truth, SIMULATED range), the synthetic
    VO fixture and the config."""
    if not V101.is_dir():
        pytest.skip(f"real data folder {V101} absent")
    d = tmp_path_factory.mktemp("euroc")
    augment(V101, d / "aug", range=True, gt=V101 / "groundtruth_alternatives/openvins_vicon2gt_V1_01_easy.csv")
    peer = read_trajectory(V101 / "peers/orbslam2_stereo.tum")
    vo = d / "synthetic_mono_vo_orbslam2_stereo_div5.tum"  # SYNTHETIC: metric ORB-SLAM2 / 5
    write_tum_file(Trajectory(peer.t_s, peer.p / VO_FACTOR, peer.q_wxyz, peer.t0_ns), vo)
    cfg = d / "euroc.yaml"
    cfg.write_text(EUROC_CONFIG)
    return {"dir": d, "aug": d / "aug", "vo": vo, "config": cfg}


@needs_data
@pytest.mark.slow
def test_euroc_v101_ate_and_scale(euroc, tmp_path):
    """No config, the default causal run (issue 14): lambda and T_WV are filter states from the
    VO's first frame, no row replayed."""
    out = tmp_path / "run"
    s = run_recording(euroc["aug"], out, vo=euroc["vo"])
    m = s["metrics"]
    assert m["ate_se3_rmse_m"] <= ATE_NO_CONFIG_M, m["ate_se3_rmse_m"]
    assert abs(s["scale"]["estimate"] / VO_FACTOR - 1.0) <= SCALE_TOL, s["scale"]
    assert s["scale"]["accepted"] and not s["replay"]["replayed"] and "ate_se3_rmse_m_offline_replay" not in m
    w = s["alignment"]
    assert not w["window_given"] and w["window_since_first_imu_s"][1] <= 5.2  # still until ~5.2 s (truth)
    assert w["window_since_first_imu_s"][1] - w["window_since_first_imu_s"][0] >= 2.0
    assert not w["used_magnetometer"] and s["imu_noise_source"] == "the recording's IMU calibration"
    assert s["simulated_streams"] == ["range"] and s["SIMULATED"] == "range SIMULATED"
    for name, c in s["streams"].items():
        if "read" in c:
            assert c["read"] == c["used"] + c["gated"] + c["unused"] + c["late"] + c["dropped"], name
    assert s["streams"]["vo"]["used"] > 2000 and s["streams"]["range"]["used"] > 2500
    for f in ("trajectory.tum", "states.csv", "config.yaml", "summary.json", "innovations.csv", "scale.csv",
              "scale_pairs.csv", "groundtruth.tum", "metrics.json", "report.html"):
        assert (out / f).is_file(), f
    cols = read_csv_columns(out / "states.csv", STATE_COLUMNS + ("flag_imu_gap", "flag_fusing", "flag_replayed"))
    assert not cols["flag_replayed"].any()
    traj = read_trajectory(out / "trajectory.tum")
    assert traj.t0_ns == 1403715273262142976 + int(round(w["window_s"][1] * 1e9))  # absolute stamps
    np.testing.assert_allclose(cols["t"], traj.t_s + traj.t0_ns * 1e-9, atol=1e-6)  # absolute seconds in both
    assert s["output"]["rate_hz"] == pytest.approx(200.0, rel=1e-3)
    assert json.loads((out / "summary.json").read_text())["metrics"]["ate_se3_rmse_m"] == m["ate_se3_rmse_m"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


@needs_data
@pytest.mark.slow
def test_euroc_v101_with_a_100_m_vo_jump_keeps_its_ate(euroc, tmp_path):
    """One 100 m jump of the VO halfway (a map that relocalized): rejected, V moved once, ATE
    within 20 % of the clean run's, a warning that says so."""
    peer = read_trajectory(euroc["vo"])
    p = np.array(peer.p)
    p[peer.t_s >= peer.t_s[0] + 0.5 * (peer.t_s[-1] - peer.t_s[0]), 0] += 100.0 / VO_FACTOR
    jumped = tmp_path / "vo_jump.tum"
    write_tum_file(Trajectory(peer.t_s, p, peer.q_wxyz, peer.t0_ns), jumped)
    clean = run_recording(euroc["aug"], tmp_path / "clean", vo=euroc["vo"], config_path=euroc["config"])
    s = run_recording(euroc["aug"], tmp_path / "jump", vo=jumped, config_path=euroc["config"])
    ate, ate_clean = s["metrics"]["ate_se3_rmse_m"], clean["metrics"]["ate_se3_rmse_m"]
    assert ate <= 1.2 * ate_clean, (ate, ate_clean)  # measured 0.0628 against 0.0611 m
    assert s["streams"]["vo"]["used"] > 0.95 * clean["streams"]["vo"]["used"]
    assert any(w.startswith("VO: rejected for vision.vo_reset_after_s") for w in s["warnings"])


def _trimmed(ds: Dataset, t_end: float) -> Dataset:
    """The first ``t_end`` seconds of a dataset (for the quicker bag comparison)."""
    def cut(stream, **fields):
        k = stream.t_s <= t_end
        return dataclasses.replace(stream, t_s=stream.t_s[k], **{f: getattr(stream, f)[k] for f in fields})
    return dataclasses.replace(
        ds, imu=cut(ds.imu, gyro_rad_s=0, acc_m_s2=0), range=cut(ds.range, range_m=0),
        truth=cut(ds.truth, p_WB=0, q_WB=0, v_WB=0, b_a=0, b_g=0), images=None)


@needs_data
@pytest.mark.slow
def test_bags_give_the_folder_trajectory(euroc, tmp_path):
    ds = _trimmed(read_asl(euroc["aug"]), 30.0)
    folder = tmp_path / "rec"
    write_asl(ds, folder)
    inputs = {"folder": folder, "ros1": write_bag(ds, tmp_path / "rec.bag", version=1),
              "ros2": write_bag(ds, tmp_path / "rec_ros2", version=2, storage="sqlite3")}
    trajs = {}
    for name, path in inputs.items():
        s = run_recording(path, tmp_path / f"out_{name}", vo=euroc["vo"], config_path=euroc["config"],
                          calib_path=folder if name != "folder" else None)
        assert s["scale"]["accepted"], name
        trajs[name] = read_trajectory(tmp_path / f"out_{name}" / "trajectory.tum")
    a = trajs["folder"]
    for name in ("ros1", "ros2"):
        b = trajs[name]
        np.testing.assert_array_equal(b.t_ns(), a.t_ns())
        print(f"{name}: max position difference to the folder {np.abs(b.p - a.p).max():.3g} m")
        assert np.abs(b.p - a.p).max() < 1e-9, (name, np.abs(b.p - a.p).max())
        assert np.abs(b.q_wxyz - a.q_wxyz).max() < 1e-9


def test_vo_file_on_the_dataset_epoch(tmp_path):
    path = tmp_path / "vo.tum"
    path.write_text("1403715273.262143 0 0 0 0 0 0 1\n1403715273.312143 0.1 0 0 0 0 0 1\n")
    vo, rep = vo_from_file(path, 1403715273262142976)
    np.testing.assert_allclose(vo.t_s, [24e-9, 0.050000024], atol=1e-12)
    assert rep["used"] == 2 and vo.p_VC[1, 0] == 0.1


def test_range_axis_from_gravity():
    f_B = np.array([9.0, 0.2, -3.8])
    n = 400
    imu = ImuStream(np.arange(n) / 200.0, np.zeros((n, 3)), np.tile(f_B, (n, 1)))
    T = range_axis_from_gravity(Dataset(imu=imu, calib=Calibration()), StaticWindow(0.0, 1.9))
    np.testing.assert_allclose(T[:3, 2], -f_B / np.linalg.norm(f_B), atol=1e-12)
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0) and not T[:3, 3].any()


def _cli_error(argv, capsys) -> str:
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 1 and len(err) == 1 and err[0].startswith("uavpose: error: "), err
    assert "Traceback" not in err[0]
    return err[0]


def test_cli_bad_input(tmp_path, capsys):
    out = tmp_path / "out"
    msg = _cli_error(["run", str(tmp_path / "missing"), "--out", str(out)], capsys)
    assert str(tmp_path / "missing") in msg and "no such file" in msg
    bag = tmp_path / "broken.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + bytes(range(256)) * 4)
    msg = _cli_error(["run", str(bag), "--out", str(out)], capsys)
    assert str(bag) in msg and "not a readable ROS bag" in msg
    n = 1000
    t = np.arange(n) / 200.0
    rec = Dataset(imu=ImuStream(t, np.zeros((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1))), calib=Calibration(),
                  t0_ns=10**18)
    write_asl(rec, tmp_path / "rec")
    vo = tmp_path / "vo.tum"
    vo.write_text("1000000000.0 0 0 0 0 0 0 1\n1000000000.05 0 0 nan 0 0 0 1\n1000000000.1 0 0 0 0 0\n")
    msg = _cli_error(["run", str(tmp_path / "rec"), "--vo", str(vo), "--out", str(out)], capsys)
    assert str(vo) in msg
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("vision:\n  sigma_p_m: fast\n")
    msg = _cli_error(["run", str(tmp_path / "rec"), "--config", str(cfg), "--out", str(out)], capsys)
    assert "sigma_p_m" in msg
    msg = _cli_error(["run", str(tmp_path / "rec"), "--align-window", "3", "2", "--out", str(out)], capsys)
    assert "--align-window" in msg
    assert not out.exists() and not [p for p in tmp_path.iterdir() if p.name.startswith(".out")]


def test_cli_run_and_augment_small(tmp_path, capsys):
    """A still, synthetic recording: aligned, written, and the folder refused when it exists."""
    n = 1200
    t = np.arange(n) / 200.0
    rng = np.random.default_rng(0)
    rec = Dataset(imu=ImuStream(t, 1e-4 * rng.standard_normal((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1))
                                + 1e-3 * rng.standard_normal((n, 3))), calib=Calibration(), t0_ns=10**18)
    write_asl(rec, tmp_path / "rec")
    assert main(["run", str(tmp_path / "rec"), "--out", str(tmp_path / "out"), "--align-window", "0", "2"]) == 0
    s = json.loads((tmp_path / "out/summary.json").read_text())
    assert s["alignment"]["window_since_first_imu_s"] == [0.0, 2.0] and s["alignment"]["window_given"]
    assert s["streams"]["imu"]["read"] == n and s["scale"]["accepted"] is False
    first = read_trajectory(tmp_path / "out/trajectory.tum")
    assert first.t0_ns == 10**18 + 2_000_000_000  # absolute time of the first output pose (after 1.995 s)
    assert "uavpose: warning: position unaided" in capsys.readouterr().err
    msg = _cli_error(["run", str(tmp_path / "rec"), "--out", str(tmp_path / "out")], capsys)
    assert "exists already" in msg
    msg = _cli_error(["augment", str(tmp_path / "rec"), "--out", str(tmp_path / "aug"), "--range"], capsys)
    assert "no ground truth" in msg and not (tmp_path / "aug").exists()


@pytest.mark.slow
def test_a_simulated_recording_is_fused_with_its_emulators_vo_noise(tmp_path):
    """`uavpose simulate paper-outdoor` then `uavpose run` with no config: the recording's VO is the
    emulator (vo0/sensor.yaml: simulated), so the filter's VO noise stays the emulator's size (the
    filter's defaults, the paper's ORB-SLAM row) instead of the real-recording defaults chosen on
    V1_01 (0.1 m, 1 deg), under which this VO was gated and the run drifted (ATE 17.9 m; 0.67 m now).
    The same VO given as a file is a VO of its own and gets the real-recording defaults."""
    from uavpose.app.run import RECORDING_VO_SIGMA_P_M, resolve_config
    from uavpose.config import VisionConfig
    from uavpose.sim.scenarios import simulate

    write_asl(simulate("paper-outdoor", 0), tmp_path / "rec")
    s = run_recording(tmp_path / "rec", tmp_path / "out")
    assert "vo" in s["simulated_streams"]
    assert s["metrics"]["ate_se3_rmse_m"] < 1.0, s["metrics"]
    ds = read_asl(tmp_path / "rec")
    assert resolve_config(None, ds)[0].vision.sigma_p_m == VisionConfig().sigma_p_m
    own = dataclasses.replace(ds, meta={**ds.meta, "simulated_streams": ["imu", "mag", "range", "truth"]})
    assert resolve_config(None, own)[0].vision.sigma_p_m == RECORDING_VO_SIGMA_P_M
    write_tum_file(Trajectory(t_s=ds.vo.t_s, p=ds.vo.p_VC, q_wxyz=ds.vo.q_VC, t0_ns=ds.t0_ns), tmp_path / "vo.tum")
    s = run_recording(tmp_path / "rec", tmp_path / "out2", vo=tmp_path / "vo.tum")
    assert "vo" not in s["simulated_streams"]
    assert yaml.safe_load((tmp_path / "out2" / "config.yaml").read_text())["vision"]["sigma_p_m"] == RECORDING_VO_SIGMA_P_M
