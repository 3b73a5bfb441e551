"""Renderer of textured test worlds (sim/render.py)."""

import numpy as np
import pytest

from uavpose.errors import InputError
from uavpose.geometry import make_pose
from uavpose.sim.render import World, default_camera, make_world, render_frame, sample_texture

CAM = default_camera()
DOWN = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])  # C z = W -z, C x = W x


@pytest.fixture(scope="module")
def world():
    return make_world(1, n_boxes=0)


def test_shape_type_and_determinism(world):
    T = make_pose(DOWN, np.array([0.5, -0.2, 3.0]))
    a = render_frame(T, CAM, world, np.random.default_rng(4))
    b = render_frame(T, CAM, world, np.random.default_rng(4))
    assert a.shape == (480, 752) and a.dtype == np.uint8
    assert np.array_equal(a, b)
    assert np.array_equal(make_world(1, n_boxes=0).texture, world.texture)
    assert a.std() > 20  # textured, not flat


def test_ground_point_lands_where_the_pinhole_projects_it(world):
    """A pixel looking straight down shows the texture at the ground point below it."""
    h = 3.0
    T = make_pose(DOWN, np.array([1.0, 2.0, h]))
    img = render_frame(T, CAM, world).astype(float)
    k = world.texture.shape[0] / world.extent_m
    for u, v in [(100, 80), (367, 248), (700, 400)]:
        x = 1.0 + h * (u - CAM.cx) / CAM.fx
        y = 2.0 - h * (v - CAM.cy) / CAM.fy
        ref = 255 * sample_texture(world.texture, np.array([(x + world.extent_m / 2) * k], np.float32),
                                    np.array([(y + world.extent_m / 2) * k], np.float32))[0]
        assert abs(img[v, u] - ref) <= 1.0


@pytest.mark.slow
def test_box_occludes_the_ground():
    box_world = World(make_world(1, n_boxes=0).texture, 60.0, np.array([[-0.5, -0.5, 0.0, 0.5, 0.5, 1.0]]))
    flat = make_world(1, n_boxes=0)
    T = make_pose(DOWN, np.array([0.0, 0.0, 3.0]))
    with_box, without = render_frame(T, CAM, box_world), render_frame(T, CAM, flat)
    # the box top (1 m under a camera at 3 m) covers +-0.25 * fx px around the centre
    c = (int(CAM.cy), int(CAM.cx))
    assert np.abs(with_box[c[0] - 50:c[0] + 50, c[1] - 50:c[1] + 50].astype(int)
                  - without[c[0] - 50:c[0] + 50, c[1] - 50:c[1] + 50]).mean() > 5
    assert np.array_equal(with_box[:40, :40], without[:40, :40])  # corners see the ground


def test_noise_exposure_and_blur(world):
    T = make_pose(DOWN, np.array([0.0, 0.0, 3.0]))
    clean = render_frame(T, CAM, world).astype(float)
    noisy = render_frame(T, CAM, world, np.random.default_rng(0), noise_sigma=3.0).astype(float)
    assert 2.5 < (noisy - clean).std() < 3.5
    blurred = render_frame(T, CAM, world, blur_px=9).astype(float)
    assert (np.diff(blurred, axis=1) ** 2).mean() < 0.6 * (np.diff(clean, axis=1) ** 2).mean()  # edge energy
    bright = render_frame(T, CAM, world, np.random.default_rng(1), noise_sigma=0.0, exposure_jitter=0.2)
    assert abs(bright.mean() - clean.mean()) > 0.5


def test_rejects_bad_pose(world):
    with pytest.raises(InputError, match="T_WC"):
        render_frame(np.eye(3), CAM, world)
