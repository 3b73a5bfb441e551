"""No command destroys an input or an earlier result: ``--out`` on, inside or above an input, an
existing folder without ``--overwrite``, a folder of unknown files with it, a second run at once,
and a demo stopped by a signal part-way."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from uavpose.cli import main
from uavpose.dataset import Calibration, Dataset, ImuStream
from uavpose.io import write_asl


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture()
def rec(tmp_path):
    """A still recording, plus files uavpose does not know (a README, a cam1 folder)."""
    n = 1200
    t = np.arange(n) / 200.0
    rng = np.random.default_rng(0)
    imu = ImuStream(t, 1e-4 * rng.standard_normal((n, 3)), np.tile([0.0, 0.0, 9.81], (n, 1)) + 1e-3 * rng.standard_normal((n, 3)))
    write_asl(Dataset(imu=imu, calib=Calibration(), t0_ns=10**18), tmp_path / "rec")
    (tmp_path / "rec/README").write_text("my notes")
    (tmp_path / "rec/mav0/cam1").mkdir()
    (tmp_path / "rec/mav0/cam1/data.csv").write_text("#timestamp [ns],filename\n")
    return tmp_path / "rec"


def _refused(argv: list[str], capsys) -> str:
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uavpose: error: ")
    return err[0]


@pytest.mark.parametrize("out", ["rec", "rec/mav0/imu0", "."])
def test_run_never_writes_over_inside_or_above_its_input(rec, capsys, out):
    before = _snapshot(rec)
    target = rec.parent / out
    msg = _refused(["run", str(rec), "--out", str(target), "--align-window", "0", "2", "--overwrite"], capsys)
    assert "input" in msg
    assert _snapshot(rec) == before


def test_augment_never_writes_over_its_input(rec, capsys):
    before = _snapshot(rec)
    msg = _refused(["augment", str(rec), "--out", str(rec), "--range", "--overwrite"], capsys)
    assert "is the input" in msg
    assert _snapshot(rec) == before


@pytest.mark.slow
def test_run_and_augment_replace_only_their_own_folders(rec, capsys, tmp_path):
    args = ["run", str(rec), "--out", str(tmp_path / "out"), "--align-window", "0", "2"]
    assert main(args) == 0
    capsys.readouterr()  # the still recording's warnings (position unaided)
    first = _snapshot(tmp_path / "out")
    assert "exists already" in _refused(args, capsys)
    assert _snapshot(tmp_path / "out") == first
    assert main(args + ["--overwrite"]) == 0
    capsys.readouterr()
    other = tmp_path / "notes"
    other.mkdir()
    (other / "a.txt").write_text("mine")
    gt = tmp_path / "gt.tum"
    gt.write_text("".join(f"{10**9 + 0.05 * i:.2f} 0 0 0 0 0 0 1\n" for i in range(120)))
    aug = ["augment", str(rec), "--range", "--gt", str(gt), "--out"]
    msg = _refused(aug + [str(other), "--overwrite"], capsys)
    assert "not a folder uavpose wrote" in msg and _snapshot(other) == {"a.txt": b"mine"}
    assert main(aug + [str(tmp_path / "aug")]) == 0
    assert main(aug + [str(tmp_path / "aug"), "--overwrite"]) == 0
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_demo_refuses_an_existing_folder_before_any_work(tmp_path, capsys):
    (tmp_path / "old").mkdir()
    (tmp_path / "old/metrics.json").write_text("{}")
    t = time.monotonic()
    msg = _refused(["demo", "--out", str(tmp_path / "old")], capsys)
    assert "exists already" in msg and time.monotonic() - t < 5.0
    assert _snapshot(tmp_path / "old") == {"metrics.json": b"{}"}


def test_the_output_under_a_file_is_refused_before_any_work(rec, tmp_path, capsys):
    (tmp_path / "f").write_text("x")
    for argv in (["run", str(rec), "--align-window", "0", "2"], ["augment", str(rec), "--range"],
                 ["simulate", "short-flight"], ["demo"], ["vo", str(rec)]):
        msg = _refused(argv + ["--out", str(tmp_path / "f/out")], capsys)
        assert f"{tmp_path / 'f'} is a file" in msg


@pytest.fixture(scope="module")
def finished_demo(tmp_path_factory) -> Path:
    """One complete demo folder, which each signal case copies as its earlier result."""
    out = tmp_path_factory.mktemp("finished") / "demo"
    exe = [sys.executable, "-m", "uavpose.cli", "demo", "--out", str(out)]
    assert subprocess.run(exe, capture_output=True, timeout=600).returncode == 0
    (out / "from-the-old-run.txt").write_text("the new run, complete, has no such file")  # the demo is deterministic
    return out


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_a_demo_stopped_part_way_leaves_the_old_folder_whole(finished_demo, tmp_path, sig):
    """Stopped once its new files are being written: the old folder is as it was. After the
    hardest stop (SIGKILL, which leaves the temporary folder behind) a new run replaces it whole."""
    out = tmp_path / "demo"
    shutil.copytree(finished_demo, out)
    exe = [sys.executable, "-m", "uavpose.cli", "demo", "--out", str(out)]
    before = _snapshot(out)
    proc = subprocess.Popen(exe + ["--overwrite"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline:  # until the new run writes its files
            tmp = [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
            if tmp and (tmp[0] / "states.csv").exists():
                break
            time.sleep(0.05)
        proc.send_signal(sig)
        proc.wait(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode != 0
    assert _snapshot(out) == before
    if sig != signal.SIGKILL:
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
        return
    assert subprocess.run(exe + ["--overwrite"], capture_output=True, timeout=600).returncode == 0
    assert not (out / "from-the-old-run.txt").exists()  # replaced whole by the complete new run
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert os.path.isfile(out / "report.html")
