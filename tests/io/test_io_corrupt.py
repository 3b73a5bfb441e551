"""Property tests: corrupted text files never raise anything but UavposeError, and counts add up.

Corruptions: random byte flips, truncation, an inserted NaN, shuffled rows, duplicated rows,
deleted rows, and random text or bytes in place of the file. Every text reader is fed them.
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from io_helpers import make_dataset
from uavpose.errors import UavposeError
from uavpose.io.asl import read_asl, write_asl
from uavpose.io.kalibr import read_kalibr_camchain, read_kalibr_imu, write_kalibr_camchain, write_kalibr_imu
from uavpose.io.trajectory import Trajectory, read_trajectory, write_trajectory

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@st.composite
def corrupted(draw, original: bytes) -> bytes:
    kind = draw(st.sampled_from(["flip", "truncate", "nan", "shuffle", "duplicate", "delete", "text", "bytes"]))
    lines = original.split(b"\n")
    if kind == "flip":
        data = bytearray(original)
        for _ in range(draw(st.integers(1, 4))):
            data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        return bytes(data)
    if kind == "truncate":
        return original[: draw(st.integers(0, len(original)))]
    if kind == "nan":
        i = draw(st.integers(0, len(lines) - 1))
        sep = b"," if b"," in lines[i] else b" "
        fields = lines[i].split(sep)
        fields[draw(st.integers(0, max(0, len(fields) - 1)))] = draw(st.sampled_from([b"nan", b"inf", b"-inf", b""]))
        lines[i] = sep.join(fields)
        return b"\n".join(lines)
    if kind == "shuffle":
        return b"\n".join(draw(st.permutations(lines)))
    if kind in ("duplicate", "delete"):
        i = draw(st.integers(0, len(lines) - 1))
        lines[i:i + 1] = [lines[i]] * (draw(st.integers(2, 5)) if kind == "duplicate" else 0)
        return b"\n".join(lines)
    if kind == "text":
        return draw(st.text(max_size=300)).encode("utf-8", errors="replace")
    return draw(st.binary(max_size=300))


def _check_reports(reports: dict) -> None:
    for name, r in reports.items():
        assert r["used"] + r["malformed"] + r["duplicate"] + r["backwards"] == r["rows"], (name, r)
        assert r["used"] >= 1


# --------------------------------------------------------------------------------- ASL streams

OUTCOMES: dict[str, list[str]] = {}


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    d = tmp_path_factory.mktemp("corrupt")
    write_asl(make_dataset(5, n_imu=240, frames=True), d / "rec")
    return d / "rec"


ASL_FILES = ["imu0/data.csv", "mag0/data.csv", "range0/data.csv", "vo0/data.csv", "cam0/data.csv",
             "state_groundtruth_estimate0/data.csv", "imu0/sensor.yaml", "cam0/sensor.yaml", "range0/sensor.yaml",
             "mag0/sensor.yaml", "body.yaml"]


def _read_corrupted_asl(base: Path, rel: str, data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        rec = Path(d) / "rec"
        shutil.copytree(base, rec)
        (rec / "mav0" / rel).write_bytes(data)
        try:
            ds = read_asl(rec)
        except UavposeError as e:
            assert "\n" not in str(e) and str(e)
            OUTCOMES.setdefault(rel, []).append("error")
            return
        _check_reports(ds.meta["read_report"])
        OUTCOMES.setdefault(rel, []).append("read")


@pytest.mark.slow
@pytest.mark.parametrize("rel", ASL_FILES)
def test_asl_file_corruption(base, rel):
    original = (base / "mav0" / rel).read_bytes()

    @SETTINGS
    @given(corrupted(original))
    def run(data):
        _read_corrupted_asl(base, rel, data)

    run()
    outcomes = OUTCOMES.get(rel, [])
    assert "read" in outcomes and "error" in outcomes, outcomes  # both branches were exercised


# --------------------------------------------------------------------------------- trajectories

def _traj_bytes(fmt: str) -> bytes:
    rng = np.random.default_rng(3)
    n = 150
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    extra = {"v": rng.normal(size=(n, 3)), "b_g": rng.normal(size=(n, 3)), "b_a": rng.normal(size=(n, 3))}
    t = Trajectory(np.arange(n) * 0.05, rng.normal(size=(n, 3)), q, 1403715273262142976, **extra)
    with tempfile.TemporaryDirectory() as d:
        write_trajectory(t, Path(d) / "t", fmt)
        return (Path(d) / "t").read_bytes()


@pytest.mark.parametrize("fmt", ["tum", "orbslam3", "kitti", "euroc_gt", "auto"])
def test_trajectory_corruption(fmt):
    original = _traj_bytes("tum" if fmt == "auto" else fmt)

    @SETTINGS
    @given(corrupted(original))
    def run(data):
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "traj.txt"
            p.write_bytes(data)
            try:
                t = read_trajectory(p, fmt=fmt)
            except UavposeError as e:
                assert "\n" not in str(e)
                return
            _check_reports({fmt: t.report})
            assert len(t) == t.report["used"]

    run()


def test_kitti_times_corruption():
    times = b"".join(f"{0.1 * i:e}\n".encode() for i in range(150))
    poses = _traj_bytes("kitti")

    @SETTINGS
    @given(corrupted(times))
    def run(data):
        with tempfile.TemporaryDirectory() as d:
            (Path(d) / "00.txt").write_bytes(poses)
            (Path(d) / "times.txt").write_bytes(data)
            try:
                t = read_trajectory(Path(d) / "00.txt", fmt="kitti")
            except UavposeError:
                return
            assert len(t) == 150

    run()


# --------------------------------------------------------------------------------- Kalibr yaml

@pytest.mark.parametrize("which", ["camchain", "imu"])
def test_kalibr_corruption(which):
    ds = make_dataset(0)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "k.yaml"
        if which == "camchain":
            write_kalibr_camchain(ds.calib.camera, ds.calib.T_BC, p)
        else:
            write_kalibr_imu(ds.calib.imu_noise, p)
        original = p.read_bytes()
    reader = read_kalibr_camchain if which == "camchain" else read_kalibr_imu

    @SETTINGS
    @given(corrupted(original))
    def run(data):
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "k.yaml"
            p.write_bytes(data)
            try:
                reader(p)
            except UavposeError:
                pass

    run()
