"""``uavpose run`` and friends on input that cannot be trusted: each ends in one line naming the
option, file or field and the problem, with exit status 1 (or exit 0 and a warning), never a
traceback and never a silent wrong result."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from uavpose.cli import main
from uavpose.dataset import Calibration, Dataset, ImuStream
from uavpose.io import write_asl
from uavpose.sim.scenarios import simulate


def _one_line_error(argv: list[str], capsys) -> str:
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uavpose: error: "), err
    return err[0]


@pytest.fixture(scope="module")
def flight(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("flight")
    write_asl(simulate("short-flight", 0), d / "rec")
    return d / "rec"


def _still(path: Path, gyro_scale: float = 1.0, acc_scale: float = 1.0) -> Path:
    n = 1200
    t = np.arange(n) / 200.0
    rng = np.random.default_rng(0)
    gyro = (np.array([0.01, -0.02, 0.015]) + 1e-4 * rng.standard_normal((n, 3))) * gyro_scale
    acc = (np.tile([0.0, 0.0, 9.81], (n, 1)) + 1e-3 * rng.standard_normal((n, 3))) * acc_scale
    write_asl(Dataset(imu=ImuStream(t, gyro, acc), calib=Calibration(), t0_ns=10**18), path)
    return path


def test_an_alignment_window_too_short_or_in_flight_is_refused(flight, tmp_path, capsys):
    out = str(tmp_path / "out")
    msg = _one_line_error(["run", str(flight), "--align-window", "0", "0.001", "--out", out], capsys)
    assert "--align-window 0 0.001: not a static window: 0.001 s is shorter than align.window_s" in msg
    msg = _one_line_error(["run", str(flight), "--align-window", "20", "23", "--out", out], capsys)
    assert "--align-window 20 23: not a static window" in msg
    assert not (tmp_path / "out").exists()


def test_no_static_window_says_when_the_gyro_looks_like_deg_per_s(tmp_path, capsys):
    rec = _still(tmp_path / "rec", gyro_scale=180.0 / np.pi)  # a 1.5 deg/s bias read as rad/s
    msg = _one_line_error(["run", str(rec), "--out", str(tmp_path / "out")], capsys)
    assert "no static window" in msg and "units deg/s, not rad/s?" in msg


def test_an_accelerometer_in_g_is_named_by_the_reader(tmp_path, capsys):
    rec = _still(tmp_path / "rec", acc_scale=1.0 / 9.81)
    msg = _one_line_error(["run", str(rec), "--out", str(tmp_path / "out")], capsys)
    assert "imu0/data.csv" in msg and "in g?" in msg


def test_eval_json_naming_a_folder_is_one_line(tmp_path, capsys):
    tum = tmp_path / "t.tum"
    tum.write_text("".join(f"{i * 0.1:.1f} {i * 0.1} {np.sin(i)} 0 0 0 0 1\n" for i in range(30)))
    (tmp_path / "folder").mkdir()
    msg = _one_line_error(["eval", str(tum), "--gt", str(tum), "--json", str(tmp_path / "folder")], capsys)
    assert str(tmp_path / "folder") in msg


def test_eval_on_a_coordinate_of_1e308_is_refused_at_once(tmp_path, capsys):
    est, gt = tmp_path / "e.tum", tmp_path / "g.tum"
    rows = [f"{i * 0.1:.1f} {i * 0.1} {np.sin(i)} 0 0 0 0 1\n" for i in range(30)]
    gt.write_text("".join(rows))
    rows[7] = "0.7 1e308 0 0 0 0 0 1\n"
    est.write_text("".join(rows))
    msg = _one_line_error(["eval", str(est), "--gt", str(gt)], capsys)
    assert f"{est}: line 8: |coordinate| above" in msg


def test_bad_numbers_in_options_and_files_are_one_line(tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    msg = _one_line_error(["vo", str(frames), "--intrinsics", "nan", "nan", "1", "1", "--out", str(tmp_path / "o")], capsys)
    assert "--intrinsics" in msg
    rec = _still(tmp_path / "rec")
    cfg = tmp_path / "latin1.yaml"
    cfg.write_bytes("vision:\n  sigma_p_m: 0.5 # \xb5m\n".encode("latin-1"))
    msg = _one_line_error(["run", str(rec), "--config", str(cfg), "--out", str(tmp_path / "o")], capsys)
    assert f"{cfg}: not UTF-8 text" in msg
    yaml_path = rec / "mav0/imu0/sensor.yaml"
    yaml_path.write_text(yaml_path.read_text() + "accelerometer_noise_density: 0.001\naccelerometer_random_walk: 0.0001\n"
                         "gyroscope_noise_density: 0.0001\ngyroscope_random_walk: 0.00001\nrate_hz: 0\n")
    msg = _one_line_error(["run", str(rec), "--out", str(tmp_path / "o")], capsys)
    assert "rate_hz" in msg and "positive" in msg


def test_report_on_a_binary_states_file_is_one_line(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "states.csv").write_bytes(bytes(range(256)) * 8)
    msg = _one_line_error(["report", str(run)], capsys)
    assert "states.csv" in msg


def test_a_report_that_fails_is_not_said_to_be_written(tmp_path, capsys, monkeypatch):
    import uavpose.eval.report as report
    from uavpose.errors import InputError

    def broken(run_dir, out_path=None):
        raise InputError("the figures could not be drawn")

    monkeypatch.setattr(report, "write_report", broken)
    rec = _still(tmp_path / "rec")
    assert main(["run", str(rec), "--align-window", "0", "2", "--out", str(tmp_path / "out")]) == 0
    cap = capsys.readouterr()
    assert "report.html" not in cap.out and "report.html not written" in cap.err
    assert json.loads((tmp_path / "out/summary.json").read_text())["report"] is None


def _edited(flight: Path, tmp_path: Path, rel: str, edit) -> Path:
    """The flight's recording with the file ``rel`` (under mav0) rewritten by ``edit(text)``."""
    import shutil

    rec = tmp_path / "rec"
    shutil.copytree(flight, rec)
    (rec / ".uavpose-output").unlink()
    f = rec / "mav0" / rel
    f.write_text(edit(f.read_text()))
    return rec



def _with_range(flight: Path, tmp_path: Path, edit) -> Path:
    """The flight's recording with its range0 readings edited by ``edit(values)``."""

    def rewrite(text: str) -> str:
        head, *lines = text.splitlines()
        rows = [ln.split(",") for ln in lines]
        values = edit(np.array([float(r[1]) for r in rows]))
        return "\n".join([head] + [f"{r[0]},{float(v)!r}" for r, v in zip(rows, values)]) + "\n"

    return _edited(flight, tmp_path, "range0/data.csv", rewrite)


@pytest.mark.slow
@pytest.mark.parametrize("what, edit", [("all zero", np.zeros_like), ("all NaN", lambda v: np.full_like(v, np.nan))])
def test_a_vo_never_fused_ends_with_a_warning_that_says_why(flight, tmp_path, capsys, what, edit):
    rec = _with_range(flight, tmp_path, edit)
    assert main(["run", str(rec), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    # vision.scale_mode "state": the VO's attitude is fused, its position never (no scale)
    assert "uavpose: warning: VO: only its attitude was fused" in err and "prior was never known" in err, what
    assert "uavpose: warning: range: none of its" in err
    s = json.loads((tmp_path / "out/summary.json").read_text())
    assert any(w.startswith("VO: only its attitude") for w in s["warnings"])


def _vo_one_row(text: str) -> str:
    return "\n".join(text.splitlines()[:2]) + "\n"


def _vo_later_by_100_s(text: str) -> str:
    head, *rows = text.splitlines()
    return "\n".join([head] + [f"{int(r.split(',')[0]) + 100 * 10**9},{r.split(',', 1)[1]}" for r in rows]) + "\n"


def _acc_clipped(text: str) -> str:
    head, *rows = text.splitlines()
    a = np.array([[float(x) for x in r.split(",")] for r in rows])
    a[:, 4:7] = np.clip(a[:, 4:7], -10.5, 10.5)
    return "\n".join([head] + [f"{int(r[0])}," + ",".join(repr(float(x)) for x in r[1:]) for r in a]) + "\n"


def test_range_limits_no_reading_passes_are_refused_naming_the_sensor_yaml(flight, tmp_path, capsys):
    rec = _edited(flight, tmp_path, "range0/sensor.yaml", lambda s: s.replace("min_range: 0.2", "min_range: 7.0"))
    msg = _one_line_error(["run", str(rec), "--out", str(tmp_path / "out")], capsys)
    assert "range0/sensor.yaml: min_range 7.0 m and max_range 6.0 m" in msg


@pytest.mark.slow
@pytest.mark.parametrize("rel, edit, says", [
    ("vo0/data.csv", _vo_one_row, ["VO: its 1 pose(s) gave no position: it has a single pose"]),
    ("vo0/data.csv", _vo_later_by_100_s, ["VO: none of its 601 poses was fused: its stamps [106.00, 130.00] s lie "
                                          "outside the IMU's [0.00, 30.00] s"]),
    ("imu0/data.csv", _acc_clipped, ["imu: the accelerometer's z axis is held at 10.5 m/s^2"]),
])
def test_a_vo_too_short_off_the_imu_clock_or_a_clipped_imu_is_named(flight, tmp_path, capsys, rel, edit, says):
    rec = _edited(flight, tmp_path, rel, edit)
    assert main(["run", str(rec), "--out", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    warnings = json.loads((tmp_path / "out/summary.json").read_text())["warnings"]
    for s in says:
        assert f"uavpose: warning: {s}" in err and any(w.startswith(s) for w in warnings), (s, err)
