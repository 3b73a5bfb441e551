"""Helpers for the eval tests: paths of the EuRoC V1_01 peers and ground truth, synthetic paths."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from uavpose.eval.trajectory import Trajectory, read_tum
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
