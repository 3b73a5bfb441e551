"""compare / format_comparison: several estimates against one truth, JSON-ready."""

from __future__ import annotations

import json

import numpy as np
import pytest
from eval_helpers import GT_PATH, peer_path, synthetic_trajectory

from uavpose.errors import InputError
from uavpose.eval.alignment import Alignment
from uavpose.eval.compare import compare, format_comparison
from uavpose.eval.trajectory import Trajectory


def test_synthetic_offsets_vanish_after_se3_but_not_without_alignment():
    gt = synthetic_trajectory(seed=1)
    shifted = Alignment("t", np.eye(3), np.array([1.0, 0.0, 0.0]), 1.0).apply(gt)
    noisy = Trajectory(gt.t_s, gt.p + np.random.default_rng(1).normal(0, 0.1, gt.p.shape), gt.q_wxyz)
    res = compare([shifted, noisy], gt, align="se3", labels=["shifted", "noisy"])
    assert [r["label"] for r in res["rows"]] == ["shifted", "noisy"]
    assert res["rows"][0]["ate"]["trans"]["rmse"] < 1e-9
    assert 0.1 < res["rows"][1]["ate"]["trans"]["rmse"] < 0.25
    raw = compare([shifted], gt, align="none")
    assert raw["rows"][0]["ate"]["trans"]["rmse"] == pytest.approx(1.0)
    assert raw["rows"][0]["table2"]["x"]["max"] == pytest.approx(1.0)
    json.dumps(res)  # JSON-ready
    text = format_comparison(res)
    assert "shifted" in text and "noisy" in text and "ATE rmse" in text and "Table 2" in text


def test_label_count_must_match():
    gt = synthetic_trajectory(seed=2)
    with pytest.raises(InputError, match="labels"):
        compare([gt, gt], gt, labels=["one"])


@pytest.mark.data
def test_peer_files_by_path():
    if not GT_PATH.exists():
        pytest.skip(f"real data absent: {GT_PATH}")
    paths = [peer_path("orbslam2_stereo.tum"), peer_path("vinsmono_vio.tum")]
    res = compare(paths, GT_PATH, align="sim3")
    labels = [r["label"] for r in res["rows"]]
    assert labels == ["orbslam2_stereo", "vinsmono_vio"]
    # the data README's own rough check: Sim3 scale 1.004 / 0.987, ATE 0.087 / 0.123 m
    scales = [r["alignment"]["s"] for r in res["rows"]]
    ates = [r["ate"]["trans"]["rmse"] for r in res["rows"]]
    assert scales == pytest.approx([1.004, 0.987], abs=0.0006)
    assert ates == pytest.approx([0.087, 0.123], abs=0.0006)
