"""metrics: statistics, RPE in seconds, path segments; table2: per-axis errors and the formatter."""

from __future__ import annotations

import numpy as np
import pytest
from eval_helpers import synthetic_trajectory

from uavpose.errors import InputError
from uavpose.eval.metrics import PAPER_TABLE2, ate, error_stats, format_table2, rpe, rpe_segments, table2_blocks
from uavpose.io.trajectory import Trajectory, from_rotations
from uavpose.geometry import rots_to_rpy, rpy_to_rot


def test_error_stats_known_values():
    s = error_stats(np.array([3.0, 4.0]))
    assert s["rmse"] == pytest.approx(np.sqrt(12.5))
    assert (s["mean"], s["median"], s["std"], s["min"], s["max"], s["sse"], s["n"]) == (3.5, 3.5, 0.5, 3.0, 4.0, 25.0, 2)


def test_ate_of_identical_trajectories_is_zero():
    gt = synthetic_trajectory(seed=1)
    result = ate(gt, gt)
    assert result["trans"]["max"] == 0.0
    assert result["rot_deg"]["max"] < 1e-6


class TestRpeSeconds:
    def test_equals_frames_on_uniform_stamps(self):
        gt = synthetic_trajectory(seed=2, dt_s=0.0625)
        est = Trajectory(gt.t_s, gt.p + np.random.default_rng(2).normal(0, 0.05, gt.p.shape), gt.q_wxyz)
        for all_pairs in (False, True):
            by_time = rpe(est, gt, 0.5, "s", all_pairs=all_pairs)
            by_frames = rpe(est, gt, 8, "frames", all_pairs=all_pairs)
            assert by_time["n_pairs"] == by_frames["n_pairs"]
            assert by_time["trans"]["rmse"] == pytest.approx(by_frames["trans"]["rmse"], rel=1e-12)

    def test_delta_too_large_is_refused(self):
        gt = synthetic_trajectory(n=10, seed=3)
        with pytest.raises(InputError, match="no pairs"):
            rpe(gt, gt, 100.0, "s")


class TestSegments:
    def straight(self) -> tuple[Trajectory, Trajectory]:
        n = 400
        t = np.arange(n) * 0.0625
        p = np.column_stack([t, np.zeros(n), np.zeros(n)])
        q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
        return Trajectory(t, 1.01 * p, q), Trajectory(t, p, q)

    def test_one_percent_scale_error_is_one_percent(self):
        est, gt = self.straight()
        rows = rpe_segments(est, gt, lengths_m=[2.0, 5.0])
        for row in rows:
            assert row["n_pairs"] > 0
            assert row["trans_pct"]["min"] == pytest.approx(1.0, abs=1e-9)
            assert row["trans_pct"]["max"] == pytest.approx(1.0, abs=1e-9)
            assert row["rot_deg"]["max"] < 1e-6

    def test_default_lengths_are_fractions_of_the_path(self):
        est, gt = self.straight()
        path = gt.p[-1, 0] - gt.p[0, 0]
        rows = rpe_segments(est, gt)
        assert [r["length_m"] for r in rows] == pytest.approx([f * path for f in (0.1, 0.2, 0.3, 0.4, 0.5)])
        assert all(r["n_pairs"] > 0 for r in rows)


class TestTable2:
    def test_known_offsets_and_yaw_wrap(self):
        gt = synthetic_trajectory(seed=4)
        rpy = rots_to_rpy(gt.rotations())
        rpy[:, 1] = np.clip(rpy[:, 1], -1.2, 1.2)  # keep away from gimbal lock
        rpy[:, 2] = np.deg2rad(179.0)
        gt = from_rotations(gt.t_s, gt.p, np.array([rpy_to_rot(a) for a in rpy]))
        d_rpy = np.deg2rad([0.5, -1.0, 2.0])  # yaw 179 deg + 2 deg wraps to -179 deg
        est_rot = np.array([rpy_to_rot(a + d_rpy) for a in rpy])
        est = from_rotations(gt.t_s, gt.p + [0.1, -0.2, 0.3], est_rot)
        b = table2_blocks(est, gt)
        for ax, want in zip(("x", "y", "z", "roll", "pitch", "yaw"), (0.1, 0.2, 0.3, 0.5, 1.0, 2.0)):
            assert b[ax]["max"] == pytest.approx(want, abs=1e-9), ax
            assert b[ax]["rmse"] == pytest.approx(want, abs=1e-9), ax
            assert b[ax]["std"] < 1e-9, ax

    def test_std_and_rmse_of_zero_mean_error(self):
        gt = synthetic_trajectory(seed=5)
        e = np.where(np.arange(len(gt)) % 2 == 0, 0.3, -0.3)
        est = Trajectory(gt.t_s, gt.p + np.column_stack([e, 2 * e, 0 * e]), gt.q_wxyz)
        b = table2_blocks(est, gt)
        assert b["x"] == pytest.approx({"max": 0.3, "std": 0.3, "rmse": 0.3})
        assert b["y"] == pytest.approx({"max": 0.6, "std": 0.6, "rmse": 0.6})

    def test_associates_before_differencing(self):
        gt = synthetic_trajectory(seed=6)
        est = gt.subset(slice(0, None, 3))
        b = table2_blocks(est, gt)
        assert b["x"]["max"] == 0.0

    def test_format_shows_ours_beside_the_paper(self):
        gt = synthetic_trajectory(seed=7)
        ours = table2_blocks(Trajectory(gt.t_s, gt.p + 0.25, gt.q_wxyz), gt)
        text = format_table2({"fused": ours, "VO only": ours})
        lines = text.splitlines()
        assert "x (m)" in lines[0] and "yaw" in lines[0]
        i_ours = next(k for k, ln in enumerate(lines) if ln.startswith("fused"))
        assert lines[i_ours + 3].startswith("paper: fused")
        assert "0.941" in text and "1.871" in text and "0.014†" in text and "947.4" in text
        assert "2.235" in text and "3.384" in text and "0.250" in text
        assert "likely radians" in lines[-1]
        assert PAPER_TABLE2["INS"]["y"] == {"rmse": 411.6}
        assert "paper" not in format_table2({"fused": ours}, paper=None)
