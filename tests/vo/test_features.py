"""Grid-spread ORB extraction and Hamming helpers (vo/features.py)."""

import numpy as np
import pytest

from uavpose.sim.render import default_camera, make_world, render_frame
from uavpose.vo.camera import Camera
from uavpose.vo.config import VoConfig
from uavpose.vo.features import OrbExtractor, hamming, spread_over_grid

from .vo_helpers import camera_path


def test_hamming_counts_bits():
    a = np.zeros((1, 32), np.uint8)
    b = np.zeros((1, 32), np.uint8)
    b[0, 0] = 0b1011
    b[0, 31] = 0xFF
    assert hamming(a, b)[0] == 11


def test_spread_keeps_one_per_cell_first():
    rng = np.random.default_rng(0)
    cluster = rng.uniform(0, 10, (200, 2))  # one cell, strong
    lone = np.array([[100.0, 100.0], [200.0, 50.0]])  # two other cells, weak
    pts = np.vstack([cluster, lone])
    score = np.r_[np.full(200, 100.0), 1.0, 1.0]
    keep = spread_over_grid(pts, score, 30, 5)
    assert {200, 201} <= set(keep.tolist()) and len(keep) == 5


def test_extract_on_rendered_frame():
    cam = default_camera()
    img = render_frame(camera_path(1)[0], cam, make_world(3, n_boxes=0), np.random.default_rng(0))
    cfg = VoConfig(n_features=800)
    f = OrbExtractor(Camera.from_model(cam), cfg).extract(img)
    assert 600 <= len(f) <= 800
    assert f.desc.shape == (len(f), 32) and f.desc.dtype == np.uint8
    # spread: most 4 x 4 image blocks hold features
    bx = (f.uv[:, 0] // (cam.width / 4)).astype(int) * 4 + (f.uv[:, 1] // (cam.height / 4)).astype(int)
    assert len(np.unique(bx)) >= 14
    assert set(np.unique(f.octave)) >= {0, 1, 2, 3}
    assert np.array_equal(f.xy, f.uv)  # no distortion


def test_black_image_gives_no_features():
    cam = Camera.from_model(default_camera())
    f = OrbExtractor(cam, VoConfig()).extract(np.zeros((480, 752), np.uint8))
    assert len(f) == 0


@pytest.mark.slow
def test_strong_threshold_first_gives_the_same_features():
    cam = default_camera()
    img = render_frame(camera_path(1)[0], cam, make_world(3, n_boxes=25, box_area_m=14, box_height_m=(0.3, 1.5)),
                       np.random.default_rng(0))
    ex = OrbExtractor(Camera.from_model(cam), VoConfig())
    a = ex.extract(img)  # the low threshold on every level
    assert ex.strong_first_levels[:2].all()
    b = ex.extract(img)  # the strong threshold first where it filled the cells
    for k in ("uv", "xy", "octave", "response", "desc"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k


@pytest.mark.slow
def test_keypoints_dropped_or_reordered_by_orb_keep_their_octave_and_score():
    cam = default_camera()
    img = render_frame(camera_path(1)[0], cam, make_world(3, n_boxes=0), np.random.default_rng(0))
    ex = OrbExtractor(Camera.from_model(cam), VoConfig(n_features=300))
    a = ex.extract(img)

    class Shuffling:
        def __init__(self, orb):
            self.orb = orb

        def compute(self, image, kps):
            out, desc = self.orb.compute(image, kps)
            keep = np.arange(len(out))[::-1][1:]  # reversed, one dropped
            return [out[i] for i in keep], desc[keep]

    ex.orb = Shuffling(ex.orb)
    b = ex.extract(img)
    keep = np.arange(len(a))[::-1][1:]
    for k in ("uv", "xy", "octave", "response", "desc"):
        assert np.array_equal(getattr(a, k)[keep], getattr(b, k)), k
