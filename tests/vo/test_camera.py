"""Camera models: distort/undistort round trips, projection, construction (vo/camera.py)."""

import numpy as np
import pytest

from uavpose.dataset import CameraModel
from uavpose.errors import InputError
from uavpose.vo.camera import Camera

EUROC = Camera(752, 480, 458.654, 457.296, 367.215, 248.375, "radtan",
               (-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05))
FISHEYE = Camera(752, 480, 460.0, 460.0, 376.0, 240.0, "equidistant", (-0.01, 0.02, -0.015, 0.004))


def _grid(cam: Camera, margin: int = 0) -> np.ndarray:
    u, v = np.meshgrid(np.linspace(margin, cam.width - 1 - margin, 40), np.linspace(margin, cam.height - 1 - margin, 30))
    return np.column_stack([u.ravel(), v.ravel()])


class TestRoundTrip:
    @pytest.mark.parametrize("cam", [EUROC, FISHEYE], ids=["radtan", "equidistant"])
    def test_undistort_then_distort_returns_raw_pixels(self, cam):
        uv = _grid(cam)
        back = cam.distort_pixels(cam.undistort_pixels(uv))
        assert np.abs(back - uv).max() < 1e-6

    @pytest.mark.parametrize("cam", [EUROC, FISHEYE], ids=["radtan", "equidistant"])
    def test_distort_then_undistort_returns_ideal_pixels(self, cam):
        ideal = cam.undistort_pixels(_grid(cam))
        assert np.abs(cam.undistort_pixels(cam.distort_pixels(ideal)) - ideal).max() < 1e-6

    def test_distortion_is_large_for_euroc(self):
        # the corners move by tens of pixels: the round trip above is not trivially met
        corner = np.array([[0.0, 0.0]])
        assert np.linalg.norm(EUROC.undistort_pixels(corner) - corner) > 30


class TestProjection:
    def test_project_unproject(self):
        rng = np.random.default_rng(0)
        p_C = np.column_stack([rng.uniform(-1, 1, 100), rng.uniform(-0.6, 0.6, 100), rng.uniform(2, 6, 100)])
        uv = EUROC.project(p_C)
        b = EUROC.unproject(uv)
        assert np.abs(b - p_C / np.linalg.norm(p_C, axis=1, keepdims=True)).max() < 1e-9

    def test_matches_opencv(self):
        cv2 = pytest.importorskip("cv2")
        rng = np.random.default_rng(1)
        p_C = np.column_stack([rng.uniform(-1, 1, 50), rng.uniform(-0.6, 0.6, 50), rng.uniform(2, 6, 50)])
        uv_cv, _ = cv2.projectPoints(p_C, np.zeros(3), np.zeros(3), EUROC.K, np.array(EUROC.coeffs))
        assert np.abs(uv_cv.reshape(-1, 2) - EUROC.project(p_C)).max() < 1e-9

    def test_no_distortion_is_identity(self):
        cam = Camera(640, 480, 500.0, 500.0, 320.0, 240.0, "none")
        uv = _grid(cam)
        assert np.abs(cam.undistort_pixels(uv) - uv).max() < 1e-9


class TestConstruction:
    def test_from_dataset_model(self):
        m = CameraModel(752, 480, 458.654, 457.296, 367.215, 248.375, "radtan", EUROC.coeffs)
        assert Camera.from_model(m) == EUROC

    def test_kalibr_names(self):
        assert Camera(10, 10, 1, 1, 5, 5, "radial-tangential").model == "radtan"
        assert Camera(10, 10, 1, 1, 5, 5, "fisheye").model == "equidistant"

    def test_unknown_model(self):
        with pytest.raises(InputError, match="distortion_model"):
            Camera(10, 10, 1, 1, 5, 5, "kannala-brandt-9")
