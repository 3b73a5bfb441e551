"""The augmented blocks' compiled path (uavpose.filter.augmented_kernel: the path-scale step and
each block's turn; the Gauss-Markov noise is numpy on both) against the readable one: every
process (random walk, Gauss-Markov of order 1 and 2 in time, distance and horizontal distance,
with and without a noise frame, path-scale drift) gives the same covariance and nominal values
to 1e-12."""

from __future__ import annotations

import numpy as np
import pytest

from uavpose.filter.augmented import (
    Constant,
    GaussMarkov,
    PathScaleDrift,
    RandomWalk,
    Travel,
    advance_blocks,
    block_steps,
    with_noise_frame,
)
from uavpose.geometry import so3_exp

from .filter_helpers import SEED, make_filter, random_spd, random_state


def _filter(rng: np.random.Generator, frames: bool):
    kf = make_filter(random_state(rng), random_spd(rng), 0.0)
    blocks = [("c", "rot", np.eye(3), 3, Constant()), ("rw", "vec", np.zeros(3), 3, RandomWalk(np.array([1e-4, 2e-4, 3e-4]))),
              ("gm1", "vec", rng.normal(size=3), 3, GaussMarkov(np.array([0.5, 0.2, 1.0]), 30.0, 1, "distance")),
              ("gm2", "vec", rng.normal(size=4), 4, GaussMarkov(np.array([0.3, 0.1]), 20.0, 2, "horizontal_distance")),
              ("gmt", "vec", rng.normal(size=3), 3, GaussMarkov(0.2, 5.0, 1, "time")),
              ("ps", "vec", rng.normal(size=4), 4, PathScaleDrift(1e-5))]
    for name, kind, value, k, process in blocks:
        n = kf.P.shape[0]
        kf.add_block(name, kind, value, 0.1 * rng.normal(size=(k, n)), random_spd(rng, k, 1e-3), process)
    if frames:
        kf.aug[2] = with_noise_frame(kf.aug[2], so3_exp(rng.normal(size=3)))
        kf.aug[3] = with_noise_frame(kf.aug[3], rng.normal(size=(2, 2)))
    return kf


@pytest.mark.parametrize("frames", [False, True])
@pytest.mark.parametrize("dist_h_m", [0.0, 0.7])
def test_compiled_block_steps_equal_the_reference(frames: bool, dist_h_m: float) -> None:
    rng = np.random.default_rng(SEED + 10 * frames + int(10 * dist_h_m))
    kf = _filter(rng, frames)
    travel = Travel(0.025, 1.3, dist_h_m, np.array([0.9, -0.5, 0.7]))
    ref, fast = block_steps(kf.aug, travel), block_steps(kf.aug, travel, compiled=True)
    assert list(ref) == list(fast) and ("gm2" in ref) == (dist_h_m > 0.0)
    for name in ref:
        for a, b in zip(ref[name], fast[name]):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12 * max(1.0, np.abs(a).max()))
    P_ref, x_ref = advance_blocks(kf.aug, kf.aug_x, kf.P, travel)
    P_fast, x_fast = advance_blocks(kf.aug, kf.aug_x, kf.P, travel, compiled=True)
    np.testing.assert_allclose(P_fast, P_ref, rtol=0, atol=1e-12 * np.abs(P_ref).max())
    assert not np.allclose(P_ref, kf.P)  # something moved
    for name in x_ref:
        np.testing.assert_allclose(x_fast[name], x_ref[name], rtol=0, atol=1e-12)
