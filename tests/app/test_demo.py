"""The main job against the paper's Table 2 (the paper's system end to end).

Bounds are the paper's own numbers: the fused row, the ORB-SLAM row +-25 % for VO alone.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from uavpose.cli import main
from uavpose.config import Config
from uavpose.app.demo import DemoConfig, run_demo
from uavpose.eval.table2 import PAPER_TABLE2

FUSED_BOUND = {ax: PAPER_TABLE2["fused"][ax]["rmse"] for ax in ("x", "y", "roll", "pitch", "yaw")}
ORB = {ax: PAPER_TABLE2["ORB-SLAM"][ax]["rmse"] for ax in ("x", "y", "roll", "pitch", "yaw")}

# The default demo's 10 seeds and the map demo's 10 are minutes each: each is run once, by one
# xdist worker (the README's test command distributes by these groups), and the tests of one
# seed or of the first four read the runs of the ten.
pytestmark = pytest.mark.slow
DEFAULT_RUNS = pytest.mark.xdist_group("demo-default")
MAP_RUNS = pytest.mark.xdist_group("demo-map")


@pytest.fixture(scope="module")
def default_runs():
    return run_demo(list(range(10)), None, report=False)


@pytest.fixture(scope="module")
def seed0(default_runs):
    return default_runs["seeds"][0]


@pytest.fixture(scope="module")
def seeds10(default_runs):
    return default_runs["mean"]


@pytest.fixture(params=[pytest.param("seed0", marks=DEFAULT_RUNS), pytest.param("seeds10", marks=DEFAULT_RUNS)])
def metrics(request):
    return request.getfixturevalue(request.param)


def test_output_rate_is_the_imu_rate(metrics):
    assert abs(metrics["rate_hz"] - 200.0) <= 2.0


def test_scale_within_two_percent(metrics):
    sc = metrics["scale"]
    assert abs(sc["estimate"] / sc["truth"] - 1.0) <= 0.02


@pytest.mark.parametrize("ax", ["roll", "pitch", "yaw"])
def test_fused_attitude_at_least_as_good_as_the_paper(metrics, ax):
    assert metrics["fused"][ax]["rmse"] <= FUSED_BOUND[ax]


@pytest.mark.parametrize("ax", ["x", "y"])
def test_fused_position_at_least_as_good_as_the_paper(metrics, ax):
    assert metrics["fused"][ax]["rmse"] <= FUSED_BOUND[ax]


@DEFAULT_RUNS
def test_the_demo_models_the_vo_error_and_beats_the_white_model(default_runs):
    """The demo's filter (vision.vo_error_model "markov") against the paper's white VO model on
    the same flights: seeds 0-3, fused horizontal RMSE sqrt(x^2 + y^2), mean over the seeds."""
    white = DemoConfig(estimator=Config())
    assert DemoConfig().estimator.vision.vo_error_model == "markov"
    horiz = {}
    for name, seeds in (("markov", default_runs["seeds"][:4]),
                        ("white", run_demo(list(range(4)), None, white, report=False)["seeds"])):
        horiz[name] = np.mean([np.hypot(m["fused"]["x"]["rmse"], m["fused"]["y"]["rmse"]) for m in seeds])
    assert horiz["markov"] < 0.8 * horiz["white"], horiz


def test_fused_position_no_worse_than_vo_alone(metrics):
    for ax in ("x", "y"):
        assert metrics["fused"][ax]["rmse"] <= 1.05 * metrics["vo"][ax]["rmse"]


@pytest.mark.parametrize("ax", ["x", "y", "roll", "pitch", "yaw"])
def test_vo_alone_close_to_the_papers_orb_slam_row(metrics, ax):
    """Seed 0's x is at the edge (measured 0.591 m, +24.9 %): with the true scale and T_WV it is
    0.475 m; the rest is T_WV's 0.1 deg of yaw from the static alignment (tilt b_a/g through the
    magnetometer heading)."""
    assert abs(metrics["vo"][ax]["rmse"] / ORB[ax] - 1.0) <= 0.25


def test_ins_alone_drifts_by_more_than_100_m(metrics):
    ins = metrics["ins"]
    rmse = float(np.sqrt(sum(ins[ax]["rmse"] ** 2 for ax in ("x", "y", "z"))))
    assert rmse > 100.0


def test_cli_demo_writes_the_run_folder(tmp_path, capsys):
    assert main(["demo", "--seed", "0", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "paper: fused" in out and "ORB-SLAM" in out
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert {"rate_hz", "scale", "fused", "vo", "ins"} <= set(m)
    for method in ("fused", "vo", "ins"):
        assert set(m[method]) == {"x", "y", "z", "roll", "pitch", "yaw"}
        assert set(m[method]["x"]) == {"max", "std", "rmse"}
    assert set(m["scale"]) >= {"estimate", "truth", "sigma"}
    rows = np.loadtxt(tmp_path / "trajectory.tum")
    assert rows.shape[1] == 8
    assert np.allclose(np.linalg.norm(rows[:, 4:8], axis=1), 1.0)
    assert abs(1.0 / np.mean(np.diff(rows[:, 0])) - 200.0) < 2.0
    assert "estimator" in (tmp_path / "config.yaml").read_text()


def test_cli_demo_seed_range_reports_the_mean(tmp_path):
    assert main(["demo", "--seeds", "0-1", "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert [s["seed"] for s in m["seeds"]] == [0, 1]
    assert m["mean"]["fused"]["x"]["rmse"] == pytest.approx(np.mean([s["fused"]["x"]["rmse"] for s in m["seeds"]]))
    assert (tmp_path / "seed_01" / "trajectory.tum").exists()


def test_cli_bad_seed_range_is_one_line_error(capsys):
    assert main(["demo", "--seeds", "9-2"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--seeds" in err[0]


@pytest.fixture(scope="module")
def map_seeds10():
    from uavpose.app.demo import map_demo_config

    return run_demo(list(range(10)), None, map_demo_config(), report=False)["mean"]


@DEFAULT_RUNS
def test_consistency_over_seeds_is_reported(seeds10):
    c = seeds10["consistency"]
    assert c["pose_nees"]["runs"] == 10 and c["pose_nees"]["times"] > 100
    assert c["nis"]["visual_pose"]["accepted"] > 20000
    runs = c["nis"]["visual_pose"]["over_runs"]
    assert runs["runs"] == 10 and runs["times"] > 2000


@MAP_RUNS
def test_filter_is_consistent_when_it_models_the_vo_error_as_the_map_carries_it(map_seeds10):
    """Issue 4: NEES and NIS on paper-outdoor over 10 seeds inside their 95 % chi-square bounds,
    the VO's errors as its map carries them (the slow error built up in the map, the along-track
    error smooth over 13 m of travel) and the filter told so. Bar-Shalom's N-run check: at each
    snapshot (NEES) or update time (NIS) the 10 seeds' average lies in the chi-square(10 d)/10
    95 % interval at about 95 % of the times: asserted >= 0.93 for the NIS (~3,000 update times)
    and >= 0.9 for the NEES (~120 snapshots, correlated in time, where a consistent filter's
    fraction moves by several per cent); the NIS pooled over every update inside the interval of
    a chi-square cut at the filter's gate, and a Gaussian's share gated (measured: pose NEES
    inside at 100 %, full state 99 %, VO NIS 5.996 in [5.942, 6.020], 19 of 29,134 gated)."""
    c = map_seeds10["consistency"]
    assert c["pose_nees"]["fraction_inside"] >= 0.9, c["pose_nees"]
    assert c["state_nees"]["fraction_inside"] >= 0.9, c["state_nees"]
    for kind in ("visual_pose", "range_height"):
        nis = c["nis"][kind]
        assert nis["mean_inside"], nis
        assert nis["over_runs"]["fraction_inside"] >= 0.93, nis["over_runs"]
    vo = c["nis"]["visual_pose"]
    assert vo["gated"] <= 0.002 * (vo["accepted"] + vo["gated"]), vo


@MAP_RUNS
def test_map_frame_demo_keeps_the_papers_accuracy(map_seeds10):
    for ax in ("x", "y", "roll", "pitch", "yaw"):
        assert map_seeds10["fused"][ax]["rmse"] <= FUSED_BOUND[ax], ax


def test_a_white_along_track_error_is_what_an_ekf_cannot_match(monkeypatch):
    """Why the map demo's along-track error is smooth (the diagnosis behind it). White, 0.78 m a
    frame along the TRUE direction of travel, which the filter knows to about a degree, its leak
    across the track (VoErrorStates.along_track) is the product of two Gaussians: right in
    variance, heavy in the tails (VO NIS 5.82 against 5.94-6.02, 0.9 % of the updates gated).
    Told that direction and the true speed (no leak), the same filter on the same 10 flights has
    its VO NIS inside the bounds and a Gaussian's share gated."""
    from uavpose.aiding.vo_errors import VoErrorStates
    from uavpose.app.demo import map_demo_config
    from uavpose.app.scoring import run_consistency
    from uavpose.eval.consistency import consistency_over_runs
    from uavpose.models.visual_pose_anchored import AlongTrack
    from uavpose.pipeline import run_pipeline
    from uavpose.sim.scenarios import simulate

    cfg = map_demo_config()
    cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, vo=dataclasses.replace(cfg.sim.vo, pos_track_length_m=0.0)),
                              estimator=dataclasses.replace(cfg.estimator, vision=dataclasses.replace(
                                  cfg.estimator.vision, vo_track_length_m=0.0)))
    per_seed = []
    for seed in range(10):
        ds = simulate(cfg.scenario, seed, cfg.sim)
        tr, R_WV_true = ds.truth, np.asarray(ds.meta["T_WV_truth"])[:3, :3]

        def told(self, kf, tr=tr, R_WV_true=R_WV_true):
            i = min(int(np.searchsorted(tr.t_s, kf.t_s - 1e-9)), len(tr.t_s) - 1)
            v_h = np.array([tr.v_WB[i, 0], tr.v_WB[i, 1], 0.0])
            speed = float(np.linalg.norm(v_h))
            if speed <= 1e-6:
                return None
            u = kf.aug_x["theta_WV"] @ R_WV_true.T @ v_h / speed  # as the filter maps V to W
            return AlongTrack(u, speed, 0.0)

        monkeypatch.setattr(VoErrorStates, "along_track", told)
        per_seed.append(run_consistency(run_pipeline(ds, cfg.estimator), ds.truth))
    vo = consistency_over_runs(per_seed, gate_probability=cfg.estimator.filter.gate_probability)["nis"]["visual_pose"]
    assert vo["mean_inside"], vo
    assert vo["gated"] <= 0.002 * (vo["accepted"] + vo["gated"]), vo
    assert vo["over_runs"]["fraction_inside"] >= 0.93, vo["over_runs"]


def test_seeds_on_a_pool_give_the_serial_results_in_order(tmp_path):
    """Several seeds on two spawned processes: each seed's scores and run folder are those of the
    seeds run one after another, in seed order (short flights: the cheap case)."""
    from uavpose.app.demo import map_demo_config
    from uavpose.app.scoring import for_json

    cfg = map_demo_config("short-flight")
    serial = run_demo([2, 0, 1], None, cfg, report=False, workers=1)
    done = []
    pooled = run_demo([2, 0, 1], tmp_path / "out", cfg, progress=done.append, report=False, workers=2)
    assert done == [2, 0, 1] and [m["seed"] for m in pooled["seeds"]] == [2, 0, 1]
    assert json.dumps(for_json(pooled), sort_keys=True) == json.dumps(for_json(serial), sort_keys=True)
    written = sorted(p.name for p in (tmp_path / "out").iterdir() if not p.name.startswith("."))  # not uavpose's mark
    assert written == ["config.yaml", "metrics.json", "seed_00", "seed_01", "seed_02"]
