"""uavpose.aiding.scale_pairs: VO frames get the range heights at their time, frames pair_dt_s
apart make a pair, and frames that never get a valid height are dropped, not kept forever."""

from __future__ import annotations

import numpy as np

from uavpose.aiding.scale import ScaleEstimator
from uavpose.aiding.scale_pairs import ScaleFrame, ScalePairs
from uavpose.config import ScaleConfig

LAMBDA = 18.265
CLIMB_M_S = 1.0
R_WV = np.eye(3)


def _frame(t: float) -> ScaleFrame:
    h = CLIMB_M_S * t
    return ScaleFrame(t, np.array([0.0, 0.0, h / LAMBDA]), np.eye(3), z_filter=h)


def _climb(cfg: ScaleConfig, seconds: float, range_valid=lambda t: True):
    """A steady climb: VO frames at 25 Hz, range readings at 10 Hz between them."""
    pairs, scale, made = ScalePairs(cfg), ScaleEstimator(cfg), []
    for k in range(int(seconds * 100) + 1):
        t = k / 100.0
        if k % 4 == 0:
            pairs.frames.append(_frame(t))
        if k % 10 == 5:
            h = CLIMB_M_S * t if range_valid(t) else None
            pairs.on_range(t, h, lambda: R_WV, scale, lambda p, t_now: made.append(p))
    return pairs, scale, made


def test_a_steady_climb_gives_the_scale_from_range_heights():
    cfg = ScaleConfig(height_source="range", end_frames=1)
    _, scale, made = _climb(cfg, 6.0)
    assert len(made) >= 8 and all(p.used for p in made)
    for p in made:
        assert abs(p.t1_s - p.t0_s - cfg.pair_dt_s) < 0.05
        assert abs(p.h - LAMBDA * p.z) < 1e-9
    lam, sigma = scale.estimate()
    assert abs(lam - LAMBDA) < 1e-9 and sigma < 1e-9


def test_filter_heights_and_averaged_ends_give_the_same_scale():
    _, scale, made = _climb(ScaleConfig(height_source="filter", end_frames=5), 6.0)
    assert len(made) >= 8
    assert abs(scale.estimate()[0] - LAMBDA) < 1e-9


def test_frames_without_a_valid_height_are_dropped_and_make_no_pair():
    cfg = ScaleConfig(height_source="range", end_frames=1)
    pairs, _, made = _climb(cfg, 6.0, range_valid=lambda t: not 2.0 < t < 4.0)  # a 2 s dropout
    assert all(not (2.1 < p.t0_s < 3.9) for p in made)
    assert len(pairs.frames) < 30  # the queue stays short
    late = [p for p in made if p.t0_s >= 4.0]
    assert late and all(abs(p.h - LAMBDA * p.z) < 1e-9 for p in late)
