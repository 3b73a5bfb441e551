"""Camera models for the VO front end: pinhole with radial-tangential or equidistant distortion.

Keypoints are detected in the raw (distorted) image and moved once into the *ideal* pinhole image
(same K, no distortion); every later step (matching, PnP, BA) works there with K alone, as ORB-SLAM
does. Conventions follow Kalibr/EuRoC: ``radtan`` = k1 k2 p1 p2, ``equidistant`` = k1 k2 k3 k4 on
the angle theta (OpenCV's fisheye model). docs/design.md section 2 (frame C: z forward, x right, y down).
Numpy only, so it is cheap to test; the inverse is a vectorised Newton iteration to 1e-12 px-level.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dataset import CameraModel
from ..errors import InputError

_MODELS = ("radtan", "equidistant", "none")
_ALIASES = {"radial-tangential": "radtan", "radtan": "radtan", "plumb_bob": "radtan",
            "equidistant": "equidistant", "fisheye": "equidistant", "none": "none", "": "none"}


@dataclass(frozen=True)
class Camera(CameraModel):
    """:class:`~uavpose.dataset.CameraModel` (its fields, in its order) with the distortion model's
    name checked and normalized (``radial-tangential``/``plumb_bob`` -> ``radtan``, ``fisheye`` ->
    ``equidistant``), four coefficients, and the projections the VO uses."""

    def __post_init__(self) -> None:
        model = _ALIASES.get(self.distortion_model.lower())
        if model is None:
            raise InputError(f"camera.distortion_model: unknown model {self.distortion_model!r} (want one of {_MODELS})")
        object.__setattr__(self, "distortion_model", model)
        c = tuple(float(v) for v in self.distortion) + (0.0,) * (4 - len(self.distortion))
        if len(c) > 4 and any(c[4:]):
            raise InputError(f"camera.distortion: expected 4 coefficients, got {len(self.distortion)}")
        object.__setattr__(self, "distortion", c[:4])

    @classmethod
    def from_model(cls, m: CameraModel) -> "Camera":
        return cls(m.width, m.height, m.fx, m.fy, m.cx, m.cy, m.distortion_model, tuple(m.distortion))

    @property
    def model(self) -> str:
        """The distortion model's normalized name."""
        return self.distortion_model

    @property
    def coeffs(self) -> tuple[float, float, float, float]:
        return self.distortion  # type: ignore[return-value]

    @property
    def is_distorted(self) -> bool:
        return self.model != "none" and any(self.coeffs)

    # -------------------------------------------------------------- normalized <-> pixel
    def to_pixel(self, xn: np.ndarray) -> np.ndarray:
        """Normalized image coordinates (N,2) -> pixels (N,2), no distortion."""
        xn = np.asarray(xn, dtype=float)
        return np.column_stack([self.fx * xn[:, 0] + self.cx, self.fy * xn[:, 1] + self.cy])

    def to_normalized(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, dtype=float)
        return np.column_stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy])

    # -------------------------------------------------------------- distortion on normalized coords
    def distort_normalized(self, xn: np.ndarray) -> np.ndarray:
        """Ideal normalized coordinates (N,2) -> distorted normalized coordinates (N,2)."""
        xn = np.asarray(xn, dtype=float)
        if not self.is_distorted:
            return xn.copy()
        x, y = xn[:, 0], xn[:, 1]
        k1, k2, k3, k4 = self.coeffs
        if self.model == "radtan":
            p1, p2 = k3, k4
            r2 = x * x + y * y
            radial = 1.0 + k1 * r2 + k2 * r2 * r2
            xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
            yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
            return np.column_stack([xd, yd])
        r = np.hypot(x, y)
        th = np.arctan(r)
        th2 = th * th
        thd = th * (1.0 + th2 * (k1 + th2 * (k2 + th2 * (k3 + th2 * k4))))
        s = np.where(r > 1e-12, thd / np.maximum(r, 1e-300), 1.0)
        return np.column_stack([x * s, y * s])

    def _distort_jacobian(self, xn: np.ndarray) -> np.ndarray:
        """d distorted / d ideal, (N,2,2), by central differences (exact enough for Newton)."""
        h = 1e-7
        j = np.empty((len(xn), 2, 2))
        for k in range(2):
            d = np.zeros(2)
            d[k] = h
            j[:, :, k] = (self.distort_normalized(xn + d) - self.distort_normalized(xn - d)) / (2 * h)
        return j

    def undistort_normalized(self, xd: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Distorted normalized (N,2) -> ideal normalized (N,2) by Newton's method on distort()."""
        xd = np.asarray(xd, dtype=float)
        if not self.is_distorted:
            return xd.copy()
        x = xd.copy()
        for _ in range(iterations):
            err = self.distort_normalized(x) - xd
            if np.abs(err).max(initial=0.0) < 1e-14:
                break
            j = self._distort_jacobian(x)
            x = x - np.linalg.solve(j, err[:, :, None])[:, :, 0]
        return x

    # -------------------------------------------------------------- pixels
    def distort_pixels(self, uv_ideal: np.ndarray) -> np.ndarray:
        """Ideal (undistorted) pixels -> raw image pixels."""
        return self.to_pixel(self.distort_normalized(self.to_normalized(uv_ideal)))

    def undistort_pixels(self, uv_raw: np.ndarray) -> np.ndarray:
        """Raw image pixels -> ideal pixels (same K, no distortion)."""
        return self.to_pixel(self.undistort_normalized(self.to_normalized(uv_raw)))

    def project(self, p_C: np.ndarray) -> np.ndarray:
        """Points in C (N,3) -> raw image pixels (N,2); points must be in front (z > 0)."""
        p_C = np.asarray(p_C, dtype=float)
        xn = p_C[:, :2] / p_C[:, 2:3]
        return self.to_pixel(self.distort_normalized(xn))

    def unproject(self, uv_raw: np.ndarray) -> np.ndarray:
        """Raw image pixels (N,2) -> unit bearing vectors in C (N,3)."""
        xn = self.undistort_normalized(self.to_normalized(uv_raw))
        b = np.column_stack([xn, np.ones(len(xn))])
        return b / np.linalg.norm(b, axis=1, keepdims=True)
