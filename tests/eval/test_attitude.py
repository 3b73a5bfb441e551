"""Attitude-only comparison: known roll/pitch/yaw offsets recovered, yaw wrap, a still reference, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from uavpose.cli import main
from uavpose.errors import InputError
from uavpose.eval.attitude import attitude_errors, circular_mean, compare_attitude
from uavpose.geometry import rpy_to_rot, rot_to_quat
from uavpose.io.trajectory import Trajectory, write_tum


def _traj(t_s, rpy_deg, p=None) -> Trajectory:
    rpy = np.radians(np.atleast_2d(rpy_deg))
    q = np.array([rot_to_quat(rpy_to_rot(a)) for a in rpy])
    return Trajectory(np.asarray(t_s, float), np.zeros((len(t_s), 3)) if p is None else p, q)


def _moving(n=200, seed=0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 10, n)
    return np.column_stack([20 * np.sin(t), 15 * np.cos(0.7 * t), 170 * np.sin(0.3 * t)]) + rng.normal(0, 0.01, (n, 3))


class TestKnownOffsets:
    def test_constant_roll_pitch_yaw_offsets(self):
        t = np.arange(200) * 0.05
        ref = _moving()
        est = ref + [0.3, -0.2, 0.0]
        e = attitude_errors(_traj(t, est), _traj(t, ref))
        assert e["roll_deg"]["mean"] == pytest.approx(0.3, abs=1e-9) and e["roll_deg"]["rmse"] == pytest.approx(0.3, abs=1e-9)
        assert e["pitch_deg"]["mean"] == pytest.approx(-0.2, abs=1e-9)
        assert e["yaw_deg"]["max"] == pytest.approx(0.0, abs=1e-9)
        assert 0.2 < e["rotation_deg"]["rmse"] < 0.5 and e["yaw_offset_deg"] is None

    def test_yaw_offset_removed_and_reported_roll_pitch_untouched(self):
        t = np.arange(200) * 0.05
        ref = _moving()
        noise = np.random.default_rng(1).normal(0, 0.5, 200)
        est = ref + np.column_stack([np.full(200, 0.1), np.zeros(200), 7.0 + noise])
        plain = attitude_errors(_traj(t, est), _traj(t, ref))
        e = attitude_errors(_traj(t, est), _traj(t, ref), remove_yaw_offset=True)
        assert e["yaw_offset_deg"] == pytest.approx(7.0 + noise.mean(), abs=1e-3)
        assert plain["yaw_deg"]["rmse"] > 6.9 and e["yaw_deg"]["rmse"] == pytest.approx(noise.std(), abs=1e-3)
        assert e["roll_deg"] == pytest.approx(plain["roll_deg"]) and e["pitch_deg"] == pytest.approx(plain["pitch_deg"])
        assert e["rotation_deg"]["rmse"] < plain["rotation_deg"]["rmse"]


class TestWrap:
    def test_yaw_across_180_is_small(self):
        e = attitude_errors(_traj([0.0, 1.0], [[0, 0, -179.0], [0, 0, 179.5]]), _traj([0.0, 1.0], [[0, 0, 179.0], [0, 0, -179.5]]))
        assert e["yaw_deg"]["max"] == pytest.approx(2.0, abs=1e-9) and e["yaw_deg"]["mean"] == pytest.approx(0.5, abs=1e-9)
        assert e["rotation_deg"]["max"] == pytest.approx(2.0, abs=1e-6)

    def test_offset_near_180_averages_circularly(self):
        d = np.radians([179.0, -179.0, 178.0, -178.0])
        assert abs(circular_mean(d)) == pytest.approx(np.pi, abs=1e-9)  # not 0, the arithmetic mean
        t = np.arange(4.0)
        ref = np.zeros((4, 3))
        est = np.column_stack([np.zeros(4), np.zeros(4), np.degrees(d)])
        e = attitude_errors(_traj(t, est), _traj(t, ref), remove_yaw_offset=True)
        assert e["yaw_deg"]["max"] == pytest.approx(2.0, abs=1e-6)


class TestStillReference:
    def test_still_reference_accepted(self):
        t = np.arange(100) * 0.01
        ref = _traj(t, np.tile([1.0, 2.0, 30.0], (100, 1)))  # no motion, no position: nothing to align
        est = _traj(t + 0.001, np.tile([1.5, 2.0, 30.0], (100, 1)), p=np.random.default_rng(2).normal(0, 1, (100, 3)))
        r = compare_attitude([est], ref, max_gap_s=0.005)
        row = r["rows"][0]
        assert row["n_matched"] == 100 and row["roll_deg"]["rmse"] == pytest.approx(0.5, abs=1e-9)
        assert r["mode"] == "attitude-only"

    def test_unequal_lengths_refused(self):
        with pytest.raises(InputError, match="associate them first"):
            attitude_errors(_traj([0.0, 1.0], np.zeros((2, 3))), _traj([0.0], np.zeros((1, 3))))


class TestCli:
    def test_eval_attitude_only_json(self, tmp_path, capsys):
        t = np.arange(50) * 0.1
        write_tum(_traj(t, np.tile([0, 0, 40.0], (50, 1))), tmp_path / "ref.tum")
        write_tum(_traj(t, np.tile([0.2, 0, 43.0], (50, 1))), tmp_path / "est.tum")
        rc = main(["eval", "--attitude-only", "--remove-yaw-offset", str(tmp_path / "est.tum"), "--gt",
                   str(tmp_path / "ref.tum"), "--json", str(tmp_path / "a.json")])
        out = capsys.readouterr().out
        assert rc == 0 and "constant yaw offset removed" in out
        row = json.loads((tmp_path / "a.json").read_text())["rows"][0]
        assert row["yaw_offset_deg"] == pytest.approx(3.0, abs=1e-6) and row["roll_deg"]["rmse"] == pytest.approx(0.2, abs=1e-6)

    def test_remove_yaw_offset_needs_attitude_only(self, tmp_path, capsys):
        write_tum(_traj([0.0, 1.0], np.zeros((2, 3))), tmp_path / "a.tum")
        rc = main(["eval", str(tmp_path / "a.tum"), "--gt", str(tmp_path / "a.tum"), "--remove-yaw-offset"])
        err = capsys.readouterr().err
        assert rc == 1 and err.strip() == "uavpose: error: --remove-yaw-offset goes with --attitude-only"
