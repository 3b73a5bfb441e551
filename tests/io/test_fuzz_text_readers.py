"""Fuzz of the text readers (issue 20): trajectories, KITTI times, Kalibr yaml, the config yaml and
the run-folder files ``report`` reads. One test body per reader, two tiers (fuzz_harness.TIERS)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fuzz_harness import TIERS, Reader, as_is, fuzz
from io_helpers import make_dataset
from uavpose.config import Config, dump_yaml, load_yaml
from uavpose.eval.run_files import STATE_COLUMNS, read_csv_columns, read_json, stream_counts, table2_rows
from uavpose.eval.trajectory import load_trajectory
from uavpose.io.kalibr import read_kalibr_camchain, read_kalibr_imu, write_kalibr_camchain, write_kalibr_imu
from uavpose.io.trajectory import Trajectory, read_trajectory, write_trajectory

N_ROWS = 101  # one bad row is under the 1 % policy, so mutated files are read as well as refused


def _trajectory(seed: int = 3) -> Trajectory:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(N_ROWS, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    extra = {k: rng.normal(size=(N_ROWS, 3)) for k in ("v", "b_g", "b_a")}
    return Trajectory(np.arange(N_ROWS) * 0.05, rng.normal(size=(N_ROWS, 3)), q, 1403715273262142976, **extra)


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz-text")


def _check_trajectory(t: Trajectory) -> None:
    r = t.report
    assert r["used"] + r["malformed"] + r["duplicate"] + r["backwards"] == r["rows"], r
    assert len(t) == r["used"] >= 1


@pytest.mark.parametrize("n", TIERS)
@pytest.mark.parametrize("fmt", ["tum", "orbslam3", "kitti", "euroc_gt", "auto"])
def test_fuzz_trajectory(work, fmt, n):
    path = work / f"traj_{fmt}.txt"
    write_trajectory(_trajectory(), path, "tum" if fmt == "auto" else fmt)
    fuzz(Reader(f"trajectory {fmt}", as_is(path), lambda: read_trajectory(path, fmt=fmt),
                _check_trajectory), n)


@pytest.mark.parametrize("n", TIERS)
def test_fuzz_kitti_times(work, n):
    folder = work / "kitti"
    folder.mkdir(exist_ok=True)
    write_trajectory(_trajectory(), folder / "00.txt", "kitti")
    original = "".join(f"{0.1 * i:e}\n" for i in range(N_ROWS)).encode()
    fuzz(Reader("kitti times.txt", {folder / "times.txt": original},
                lambda: read_trajectory(folder / "00.txt", fmt="kitti"), _check_trajectory, (str(folder),)), n)


@pytest.mark.parametrize("n", TIERS)
@pytest.mark.parametrize("which", ["camchain", "imu"])
def test_fuzz_kalibr(work, which, n):
    ds = make_dataset(0)
    path = work / f"kalibr_{which}.yaml"
    if which == "camchain":
        write_kalibr_camchain(ds.calib.camera, ds.calib.T_BC, path)
    else:
        write_kalibr_imu(ds.calib.imu_noise, path)
    reader = read_kalibr_camchain if which == "camchain" else read_kalibr_imu
    fuzz(Reader(f"kalibr {which}", as_is(path), lambda: reader(path)), n)


@pytest.mark.parametrize("n", TIERS)
def test_fuzz_config_yaml(work, n):
    path = work / "config.yaml"
    fuzz(Reader("config yaml", {path: dump_yaml(Config()).encode()}, lambda: load_yaml(Config, path)), n)


# ------------------------------------------------------------------ the run folder of `report`

def _states_csv() -> bytes:
    rng = np.random.default_rng(1)
    cols = [c for c in STATE_COLUMNS if c != "phase"] + ["flag_imu_gap", "phase"]
    rows = [",".join([f"{0.1 * i:.3f}"] + [f"{v:.6g}" for v in rng.normal(size=len(cols) - 2)] + ["fuse"])
            for i in range(40)]
    return ("\n".join([",".join(cols)] + rows) + "\n").encode()


def _run_files() -> dict[str, tuple[bytes, object]]:
    """name -> (valid bytes, reader of that file as report/eval read it)."""
    summary = {"streams": {"vo": {"used": 10, "gated": 1, "late": 0}, "range": {"used": 5, "gated": 0, "late": 2}}}
    metrics = {"table2": {"x": {"rmse": 0.1, "mean": 0.05}, "y": {"rmse": 0.2, "mean": 0.1}}}
    innovations = b"t,type,nis,dof,accepted\n" + b"".join(f"{0.1 * i:.1f},vo,{0.5 * i:.2f},6,1\n".encode()
                                                        for i in range(30))
    return {
        "states.csv": (_states_csv(), lambda p: read_csv_columns(p, ("t",))),
        "streams.csv": (b"stream,used,gated,late\nvo,10,1,0\nrange,5,0,2\nmag,7,0,0\n", lambda p: stream_counts(p.parent)),
        "summary.json": (json.dumps(summary).encode(), lambda p: stream_counts(p.parent)),
        "metrics.json": (json.dumps(metrics).encode(), lambda p: table2_rows(read_json(p))),
        "innovations.csv": (innovations, read_csv_columns),
    }


@pytest.mark.parametrize("n", TIERS)
@pytest.mark.parametrize("name", ["states.csv", "streams.csv", "summary.json", "metrics.json", "innovations.csv",
                                  "trajectory.tum"])
def test_fuzz_run_folder_file(work, name, n):
    run = work / f"run_{name}"
    run.mkdir(exist_ok=True)
    path = run / name
    if name == "trajectory.tum":
        write_trajectory(_trajectory(), path, "tum")
        original, reader = path.read_bytes(), load_trajectory
    else:
        original, reader = _run_files()[name]
    fuzz(Reader(f"run folder {name}", {path: original}, lambda: reader(path), names=(path.name, str(run))), n)
