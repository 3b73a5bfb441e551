"""Options and config checked before any work (issue 20, item 2): each case the CLI fuzz suite
(``test_cli_fuzz.py``) found, as a focused test. The work is replaced by a function that fails
the test if it is called, so each refusal is shown to come before it."""

from __future__ import annotations

import hashlib
import io
import os
import sys

import numpy as np
import pytest

import uavpose.app.run
import uavpose.eval.compare
import uavpose.sim.scenarios
from uavpose.app.options import MAX_SEEDS
from uavpose.cli import main
from uavpose.config import Config, load_yaml
from uavpose.dataset import Calibration, CameraModel, Dataset, ImuStream
from uavpose.errors import ConfigError
from uavpose.io import write_asl


def _refused(argv: list[str], capsys) -> str:
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("uavpose: error: "), err
    return err[0]


def _never(*_args, **_kwargs):
    raise AssertionError("the work started before the options were checked")


@pytest.fixture()
def tum(tmp_path):
    path = tmp_path / "t.tum"
    path.write_text("".join(f"{0.1 * i:.1f} {np.cos(i)} {np.sin(i)} {0.1 * i} 0 0 0 1\n" for i in range(30)))
    return path


def test_a_seed_range_too_long_to_run_is_refused_not_a_traceback(capsys):
    msg = _refused(["demo", "--seeds", "0-99999999999999999999"], capsys)  # was OverflowError from list(range)
    assert "--seeds" in msg and f"at most {MAX_SEEDS}" in msg


@pytest.mark.parametrize("argv, flag", [(["demo", "--seeds", ""], "--seeds"), (["demo", "--out", ""], "--out")])
def test_an_empty_seed_range_or_output_path_is_refused_not_ignored(argv, flag, capsys, monkeypatch):
    import uavpose.app.demo

    monkeypatch.setattr(uavpose.app.demo, "simulate", _never)  # was: seed 0, no output, minutes of work
    assert _refused(argv, capsys).startswith(f"uavpose: error: {flag}")


@pytest.mark.parametrize("scenario, out, expect", [("no-such", "out", "unknown scenario"),
                                                    ("paper-outdoor", "afile", "exists and is not a folder"),
                                                    ("paper-outdoor", "afile/x", "is a file")])
def test_simulate_checks_its_scenario_and_output_before_simulating(tmp_path, monkeypatch, capsys, scenario, out, expect):
    (tmp_path / "afile").write_text("x")
    monkeypatch.setattr(uavpose.sim.scenarios, "simulate", _never)
    assert expect in _refused(["simulate", scenario, "--out", str(tmp_path / out)], capsys)


@pytest.mark.parametrize("option, value", [("--max-gap", "nan"), ("--max-gap", "0"), ("--max-gap", "-1"),
                                           ("--max-gap", "inf"), ("--offset", "nan"), ("--offset", "-inf")])
def test_eval_refuses_a_time_gap_or_offset_that_cannot_work(tum, monkeypatch, capsys, option, value):
    monkeypatch.setattr(uavpose.eval.compare, "associate_trajectories", _never)
    msg = _refused(["eval", str(tum), "--gt", str(tum), f"{option}={value}"], capsys)
    assert msg.startswith(f"uavpose: error: {option}: expected a finite number")


def test_eval_never_writes_its_json_over_an_input(tum, tmp_path, monkeypatch, capsys):
    cam = CameraModel(32, 24, 30.0, 30.0, 16.0, 12.0, "radtan", (0.0,) * 4)
    t = np.arange(100) / 200.0
    write_asl(Dataset(imu=ImuStream(t, np.zeros((100, 3)), np.tile([0, 0, 9.81], (100, 1))),
                      calib=Calibration(camera=cam), t0_ns=0), tmp_path / "calib")
    inside = tmp_path / "calib/mav0/imu0/data.csv"
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in (tum, inside)}
    monkeypatch.setattr(uavpose.eval.compare, "associate_trajectories", _never)
    base = ["eval", str(tum), "--gt", str(tum), "--camera", str(tmp_path / "calib"), "--json"]
    assert "is the input" in _refused(base + [str(tum)], capsys)
    assert "lies inside the input" in _refused(base + [str(inside)], capsys)  # was overwritten
    assert "is a folder" in _refused(base + [str(tmp_path)], capsys)
    assert "not a writable folder" in _refused(base + [str(tmp_path / "no/such/r.json")], capsys)
    assert {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in before} == before


@pytest.mark.parametrize("yaml_text, expect", [
    ("imu:\n  rate_hz: -200\n", "imu.rate_hz: expected > 0"),  # the imu section had no check
    ("imu:\n  gyroscope_noise_density: 0\n", "imu.gyroscope_noise_density: expected > 0"),
    ("vision:\n  vo_att_drift_C_rad_sqrt_s: [0.1, 0.1]\n", "expected a list of 3, got 2"),  # was accepted
    ("filter:\n  gate_probability: 1.5\n", "filter.gate_probability: expected in (0, 1)"),
])
def test_run_refuses_a_config_that_cannot_work_before_reading_the_recording(tmp_path, monkeypatch, capsys,
                                                                             yaml_text, expect):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(yaml_text)
    monkeypatch.setattr(uavpose.app.run, "read_input", _never)
    msg = _refused(["run", str(tmp_path / "no-such-recording"), "--config", str(cfg), "--out", str(tmp_path / "o")],
                   capsys)
    assert str(cfg) in msg and expect in msg  # the file and the field


@pytest.mark.parametrize("window", [["nan", "1"], ["0", "inf"], ["2", "1"], ["-1", "1"]])
def test_run_refuses_an_alignment_window_that_cannot_be_before_reading(tmp_path, monkeypatch, capsys, window):
    monkeypatch.setattr(uavpose.app.run, "read_input", _never)
    msg = _refused(["run", str(tmp_path), "--align-window", *window, "--out", str(tmp_path / "o")], capsys)
    assert "--align-window: need finite 0 <= T0 < T1" in msg


def test_config_range_errors_name_the_file_and_type_errors_keep_their_form(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("scale:\n  gamma: 2\n")
    with pytest.raises(ConfigError, match=rf"^{path}: scale.gamma: expected in \(0, 1\]"):
        load_yaml(Config, path)
    path.write_text("scale:\n  gamma: abc\n")
    with pytest.raises(ConfigError, match=rf"^{path}.scale.gamma: expected a number"):
        load_yaml(Config, path)


def test_a_file_name_that_is_not_utf8_prints_as_its_bytes_not_a_traceback(tmp_path, monkeypatch):
    """A UTF-8 terminal's stdout encodes strictly: ``wrote caf\\xe9/...`` raised UnicodeEncodeError
    once the work was done."""
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="strict")
    monkeypatch.setattr(sys, "stdout", out)
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "short-flight", "--out", "caf\udce9"]) == 0
    out.flush()
    assert b"wrote caf\xe9/mav0" in out.buffer.getvalue()
    assert os.listdir(tmp_path) == ["caf\udce9"]


def test_an_output_with_a_tilde_inside_the_input_folder_is_refused(tmp_path, monkeypatch, capsys):
    """Found by the CLI fuzz: ``export-reference .. --out '~nobody/out'`` from a folder inside the
    input ``..``: the check resolved ~nobody (its home, outside the input) while the writes went to
    ./~nobody/out, inside it (io.output_folder now takes a quoted ~ literally in both)."""
    import uavpose.app.export_reference

    monkeypatch.setattr(uavpose.app.export_reference, "read_px4_reference", _never)
    (tmp_path / "work").mkdir()
    monkeypatch.chdir(tmp_path / "work")
    assert "input" in _refused(["export-reference", "..", "--out", "~nobody/out"], capsys)


@pytest.mark.parametrize("value", ["nan", "inf", "200", "-180.5"])
def test_run_refuses_a_declination_that_cannot_be_before_reading(tmp_path, monkeypatch, capsys, value):
    monkeypatch.setattr(uavpose.app.run, "read_input", _never)
    msg = _refused(["run", str(tmp_path), f"--declination={value}", "--out", str(tmp_path / "o")], capsys)
    assert msg.startswith("uavpose: error: --declination: expected degrees in [-180, 180]")


def test_eval_attitude_only_checks_its_options_as_eval_does(tum, tmp_path, monkeypatch, capsys):
    import uavpose.eval.attitude

    monkeypatch.setattr(uavpose.eval.attitude, "associate_trajectories", _never)
    base = ["eval", str(tum), "--gt", str(tum), "--attitude-only"]
    assert "--max-gap: expected a finite number > 0" in _refused(base + ["--max-gap", "nan"], capsys)
    assert "is the input" in _refused(base + ["--json", str(tum)], capsys)  # was overwritten


def test_live_refuses_an_empty_log_path_not_a_default_name(capsys, monkeypatch):
    """``--log ''`` was taken as no --log (a default file name): refused like ``--out ''``."""
    import uavpose.app.live

    monkeypatch.setattr(uavpose.app.live, "open_connection", _never)
    msg = _refused(["live", "--mavlink", "udpin:127.0.0.1:14540", "--log", ""], capsys)
    assert msg == "uavpose: error: --log: an empty path"
