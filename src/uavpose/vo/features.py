"""ORB features spread over the image by a grid (ORB-SLAM's extractor, simplified).

Per pyramid level: FAST at a low threshold, then the strongest corners of each grid cell are kept
first (which is what ORB-SLAM's 20/7 two-threshold FAST and quadtree achieve), up to the level's
share of ``n_features`` (a geometric series over the levels, as ORB-SLAM). Descriptors are rBRIEF
from cv2.ORB at the keypoint's level. Orientation is not computed (upright ORB): frame-to-frame
and window matching see small in-plane rotation, and it halves the cost. Hamming helpers too.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .camera import Camera
from .config import VoConfig

_POPCOUNT = np.array([bin(i).count("1") for i in range(256)], dtype=np.uint8)


@dataclass
class Features:
    """Keypoints of one frame. ``uv`` raw pixels, ``xy`` ideal (undistorted) pixels, level 0."""

    uv: np.ndarray  # (N,2) raw image pixels
    xy: np.ndarray  # (N,2) undistorted pixels (same K)
    octave: np.ndarray  # (N,) pyramid level
    response: np.ndarray  # (N,) FAST score
    desc: np.ndarray  # (N,32) uint8

    def __len__(self) -> int:
        return len(self.uv)


def hamming(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Bitwise Hamming distance of descriptor rows a (...,32) and b (...,32), broadcast."""
    return _POPCOUNT[np.bitwise_xor(a, b)].sum(axis=-1, dtype=np.int32)


def _level_budgets(cfg: VoConfig) -> np.ndarray:
    f = 1.0 / cfg.scale_factor
    n0 = cfg.n_features * (1 - f) / (1 - f ** cfg.n_levels)
    n = np.round(n0 * f ** np.arange(cfg.n_levels)).astype(int)
    n[0] += cfg.n_features - n.sum()
    return np.maximum(n, 0)


def _spread(pts: np.ndarray, score: np.ndarray, cell: int, budget: int) -> np.ndarray:
    """Indices of up to ``budget`` points: the best of every grid cell first, then the strongest rest."""
    if len(pts) <= budget:
        return np.arange(len(pts))
    order = np.argsort(-score, kind="stable")
    cid = (pts[order, 1] // cell).astype(np.int64) * 100000 + (pts[order, 0] // cell).astype(np.int64)
    _, first = np.unique(cid, return_index=True)
    best = np.sort(first)[:budget]
    if len(best) < budget:
        rest = np.ones(len(order), bool)
        rest[best] = False
        best = np.r_[best, np.flatnonzero(rest)[: budget - len(best)]]
    return order[best]


class OrbExtractor:
    """Grid-spread FAST + ORB descriptors on an image pyramid (see module doc)."""

    def __init__(self, camera: Camera, cfg: VoConfig) -> None:
        self.camera = camera
        self.cfg = cfg
        self.budgets = _level_budgets(cfg)
        self.scales = cfg.scale_factor ** np.arange(cfg.n_levels)
        self.fast = cv2.FastFeatureDetector_create(threshold=cfg.fast_threshold, nonmaxSuppression=True)
        self.orb = cv2.ORB_create(nfeatures=cfg.n_features, scaleFactor=cfg.scale_factor,
                                  nlevels=cfg.n_levels, edgeThreshold=cfg.edge_px, patchSize=31)

    def extract(self, image: np.ndarray) -> Features:
        cfg = self.cfg
        img = image if image.dtype == np.uint8 else np.clip(image, 0, 255).astype(np.uint8)
        kps: list[cv2.KeyPoint] = []
        level = img
        for lv in range(cfg.n_levels):
            if lv > 0:
                s = self.scales[lv]
                size = (int(round(img.shape[1] / s)), int(round(img.shape[0] / s)))
                level = cv2.resize(img, size, interpolation=cv2.INTER_LINEAR)
            h, w = level.shape
            if min(h, w) <= 2 * cfg.edge_px + 2:
                break
            found = self.fast.detect(level)
            if not found:
                continue
            pts = cv2.KeyPoint_convert(found)
            score = np.array([k.response for k in found], dtype=np.float32)
            e = cfg.edge_px
            ok = (pts[:, 0] >= e) & (pts[:, 1] >= e) & (pts[:, 0] < w - e) & (pts[:, 1] < h - e)
            pts, score = pts[ok], score[ok]
            keep = _spread(pts, score, cfg.grid_cell_px, int(self.budgets[lv]))
            # level pixel centre i lies at (i + 0.5) * s - 0.5 in the full image (cv2.resize)
            sx, sy = img.shape[1] / w, img.shape[0] / h
            for i in keep:
                kps.append(cv2.KeyPoint((float(pts[i, 0]) + 0.5) * sx - 0.5, (float(pts[i, 1]) + 0.5) * sy - 0.5,
                                        31.0 * float(self.scales[lv]), 0.0, float(score[i]), lv, len(kps)))
        if kps:
            kps_out, desc = self.orb.compute(img, kps)
        else:
            kps_out, desc = [], None
        if desc is None or not kps_out:
            empty = np.zeros((0, 2))
            return Features(empty, empty, np.zeros(0, int), np.zeros(0), np.zeros((0, 32), np.uint8))
        uv = cv2.KeyPoint_convert(kps_out).astype(float)
        octave = np.array([k.octave for k in kps_out], dtype=int)
        response = np.array([k.response for k in kps_out], dtype=float)
        xy = self.camera.undistort_pixels(uv) if self.camera.is_distorted else uv.copy()
        return Features(uv, xy, octave, response, desc)
