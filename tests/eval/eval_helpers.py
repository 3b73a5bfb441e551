"""Helpers for the eval tests: paths of the EuRoC V1_01 peers and ground truth, synthetic paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uavpose.io.trajectory import Trajectory
from uavpose.geometry import quat_exp, quat_mul

REPO = Path(__file__).resolve().parents[2]
EUROC = REPO.parent / "shared" / "data" / "euroc_V1_01"
GT_PATH = EUROC / "groundtruth_alternatives" / "openvins_V1_01_easy_original_tum.txt"
PEERS = ["orbslam2_stereo.tum", "vinsmono_vio.tum", "rpgvislam_mono_imu_ba_run0.txt"]


def peer_path(name: str) -> Path:
    path = EUROC / "peers" / name
    if not path.exists():
        pytest.skip(f"real data absent: {path}")
    return path


def synthetic_trajectory(n: int = 400, seed: int = 0, dt_s: float = 0.05) -> Trajectory:
    """A smooth 3-D path with a turning, rolling attitude (seeded)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * dt_s
    a = rng.uniform(1.0, 3.0, 3)
    w = rng.uniform(0.1, 0.4, 3)
    p = np.column_stack([a[0] * np.sin(w[0] * t), a[1] * np.cos(w[1] * t), 0.5 * a[2] * np.sin(w[2] * t + 1.0)])
    q = np.empty((n, 4))
    cur = quat_exp(rng.normal(0, 1, 3))
    rate = rng.normal(0, 0.3, 3)
    for k in range(n):
        q[k] = cur
        cur = quat_mul(cur, quat_exp(rate * dt_s))
    return Trajectory(t, p, q)


def write_run_dir(run_dir: Path, full: bool = True, seed: int = 0) -> Path:
    """A small synthetic run directory in the layout of uavpose.eval.run_files (seeded)."""
    import json

    from uavpose.eval.trajectory import format_tum

    rng = np.random.default_rng(seed)
    run_dir.mkdir(parents=True, exist_ok=True)
    gt = synthetic_trajectory(n=300, seed=seed, dt_s=0.05)
    dq = np.array([quat_exp(d) for d in rng.normal(0, 0.01, (len(gt), 3))])
    est = Trajectory(gt.t_s, gt.p + rng.normal(0, 0.05, gt.p.shape), np.array([quat_mul(a, b) for a, b in zip(gt.q_wxyz, dq)]))
    (run_dir / "trajectory.tum").write_text(format_tum(est))
    if not full:
        return run_dir
    (run_dir / "groundtruth.tum").write_text(format_tum(gt))
    _write_states(run_dir, est)
    _write_innovations_and_scale(run_dir, est, rng)
    (run_dir / "streams.csv").write_text("stream,used,gated,late\nvisual_pose,140,10,2\nrange,95,5,0\nmag,0,0,0\n")
    (run_dir / "metrics.json").write_text(json.dumps({"table2": {"fused": {ax: {"max": 1.0, "std": 0.2, "rmse": 0.5} for ax in ("x", "y", "z", "roll", "pitch", "yaw")}}}))
    (run_dir / "config.yaml").write_text("eskf:\n  gate_probability: 0.999  # chi2 quantile\nscale:\n  min_pairs: 8\n")
    return run_dir


def _write_states(run_dir: Path, est: Trajectory) -> None:
    """states.csv of ``est`` with constant biases and sigmas, a phase column and a flag."""
    from uavpose.eval.run_files import STATE_COLUMNS

    n = len(est)
    cols = {"t": est.t_s}
    for k, a in enumerate("xyz"):
        cols[f"p_{a}"] = est.p[:, k]
        cols[f"v_{a}"] = np.gradient(est.p[:, k], est.t_s)
        cols[f"ba_{a}"] = np.full(n, 0.01 * (k + 1))
        cols[f"bg_{a}"] = np.full(n, 0.001 * (k + 1))
        for b, s in (("p", 0.05), ("th", 0.01), ("v", 0.1), ("ba", 0.02), ("bg", 0.002)):
            cols[f"sigma_{b}_{a}"] = np.full(n, s)
    for k, a in enumerate("wxyz"):
        cols[f"q_{a}"] = est.q_wxyz[:, k]
    cols["scale"] = np.where(est.t_s > 3.0, 18.2, np.nan)
    cols["sigma_scale"] = np.where(est.t_s > 3.0, 0.2, np.nan)
    phase = np.where(est.t_s < 1.0, "align", np.where(est.t_s < 3.0, "scale", "fuse"))
    flag = (np.arange(n) % 97 == 0).astype(int)
    names = list(STATE_COLUMNS) + ["flag_imu_gap"]
    lines = [",".join(names)]
    for i in range(n):
        vals = [f"{cols[c][i]:.9g}" if c not in ("phase",) else phase[i] for c in STATE_COLUMNS]
        lines.append(",".join(vals + [str(flag[i])]))
    (run_dir / "states.csv").write_text("\n".join(lines) + "\n")


def _write_innovations_and_scale(run_dir: Path, est: Trajectory, rng: np.random.Generator) -> None:
    """innovations.csv (chi-square NIS draws), scale.csv, time_offset.csv and scale_pairs.csv (seeded by ``rng``)."""
    t_vo = est.t_s[::2]
    nis_vo = rng.chisquare(6, len(t_vo))
    t_r = est.t_s[::3]
    nis_r = rng.chisquare(1, len(t_r))
    rows = [(t, "visual_pose", v, 6, int(v < 22.46)) for t, v in zip(t_vo, nis_vo)]
    rows += [(t, "range", v, 1, int(v < 10.83)) for t, v in zip(t_r, nis_r)]
    rows.sort()
    (run_dir / "innovations.csv").write_text(
        "t,type,nis,dof,accepted\n" + "".join(f"{t:.6f},{k},{v:.6f},{d},{a}\n" for t, k, v, d, a in rows)
    )
    t_s = np.arange(1.0, 3.0, 0.25)
    lam = 18.265 + 2.0 * np.exp(-(t_s - 1.0))
    (run_dir / "scale.csv").write_text(
        "t,estimate,sigma,n_pairs\n" + "".join(f"{t},{l:.6f},{0.5 / (k + 1):.6f},{k + 2}\n" for k, (t, l) in enumerate(zip(t_s, lam)))
    )
    t_d = 0.03 + 0.02 * np.exp(-(t_s - 1.0))  # t_d [s] converging, its sigma shrinking
    (run_dir / "time_offset.csv").write_text(
        "t,estimate,sigma\n" + "".join(f"{t},{d:.6f},{0.05 / (k + 1):.6f}\n" for k, (t, d) in enumerate(zip(t_s, t_d)))
    )
    z = rng.uniform(0.005, 0.05, 12)
    h = 18.265 * z + rng.normal(0, 0.01, 12)
    (run_dir / "scale_pairs.csv").write_text(
        "z_vo,h_range,weight,used\n" + "".join(f"{a:.6f},{b:.6f},1.0,{int(k != 3)}\n" for k, (a, b) in enumerate(zip(z, h)))
    )
