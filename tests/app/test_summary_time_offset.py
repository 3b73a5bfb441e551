"""t_d in summary.json and time_offset.csv (docs/design.md 3.9): the last estimate and its sigma,
the prior while no VO pose was fused, the fixed value when it is no state; the csv round trip."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from uavpose.app.run_folder import write_time_offset
from uavpose.app.summary import time_offset_summary
from uavpose.config import Config, VisionConfig
from uavpose.eval.run_files import TIME_OFFSET_COLUMNS, read_csv_columns

T0_NS = 1_403_636_579_758_555_392  # V1_01's first stamp


def _res(log, **vision):
    return SimpleNamespace(config=Config(vision=VisionConfig(**vision)), time_offset=tuple(log))


def test_the_last_estimate_and_its_sigma() -> None:
    s = time_offset_summary(_res([(1.0, 0.01, 0.02), (2.0, 0.031, 0.004)]))
    assert (s["estimate_s"], s["sigma_s"], s["updates"], s["estimated"]) == (0.031, 0.004, 2, True)
    assert (s["prior_s"], s["prior_sigma_s"]) == (0.0, 0.05)
    assert "t + t_d" in s["convention"]


def test_the_prior_while_nothing_was_fused_and_a_fixed_offset() -> None:
    s = time_offset_summary(_res([], time_offset_s=-0.01, time_offset_sigma_s=0.03))
    assert (s["estimate_s"], s["sigma_s"], s["updates"]) == (-0.01, 0.03, 0)
    s = time_offset_summary(_res([], time_offset_s=0.02, time_offset_sigma_s=0.0))
    assert (s["estimate_s"], s["sigma_s"], s["estimated"]) == (0.02, None, False)


def test_time_offset_csv_round_trip(tmp_path) -> None:
    log = [(0.5, 0.0123456789, 0.0201), (10.25, -0.03, 0.0015)]
    write_time_offset(tmp_path / "time_offset.csv", _res(log), T0_NS)
    cols = read_csv_columns(tmp_path / "time_offset.csv", TIME_OFFSET_COLUMNS)
    assert cols["t"][1] - cols["t"][0] == pytest.approx(9.75, abs=1e-6)
    assert cols["t"][0] == pytest.approx(T0_NS * 1e-9 + 0.5, abs=1e-6)
    assert cols["estimate"].tolist() == pytest.approx([0.0123456789, -0.03], abs=1e-12)
    assert cols["sigma"].tolist() == pytest.approx([0.0201, 0.0015], rel=1e-6)
    write_time_offset(tmp_path / "empty.csv", _res([]), T0_NS)
    assert (tmp_path / "empty.csv").read_text() == ",".join(TIME_OFFSET_COLUMNS) + "\n"
