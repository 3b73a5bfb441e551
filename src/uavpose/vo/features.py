"""ORB features spread over the image by a grid (ORB-SLAM's extractor, simplified).

Per pyramid level: FAST at a low threshold, then the strongest corners of each grid cell are kept
first (which is what ORB-SLAM's 20/7 two-threshold FAST and quadtree achieve), up to the level's
share of ``n_features`` (a geometric series over the levels, as ORB-SLAM). Where a level's cells
are mostly textured, FAST runs first at a higher threshold: when the strong corners alone fill as
many cells as the level's budget, the pick is the one the low threshold gives (see
``OrbExtractor._level_corners``), at about half the corners to score. Descriptors are rBRIEF
from cv2.ORB at the keypoint's level. Orientation is not computed (upright ORB): frame-to-frame
and window matching see small in-plane rotation, and it halves the cost. Hamming helpers too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .camera import Camera
from .config import VoConfig

# FAST threshold of the first try on a level [grey]; it only changes speed, never the features
_FAST_STRONG_THRESHOLD = 20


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
    """Bitwise Hamming distance of descriptor rows a (...,32) and b (...,32), broadcast.

    Counted on 4 uint64 words per descriptor (a quarter of the table look-ups of bytes)."""
    a64 = np.ascontiguousarray(a, dtype=np.uint8).view(np.uint64)
    b64 = np.ascontiguousarray(b, dtype=np.uint8).view(np.uint64)
    return np.bitwise_count(np.bitwise_xor(a64, b64)).sum(axis=-1, dtype=np.int32)


def _level_budgets(cfg: VoConfig) -> np.ndarray:
    f = 1.0 / cfg.scale_factor
    n0 = cfg.n_features * (1 - f) / (1 - f ** cfg.n_levels)
    n = np.round(n0 * f ** np.arange(cfg.n_levels)).astype(int)
    n[0] += cfg.n_features - n.sum()
    return np.maximum(n, 0)


def spread_over_grid(pts: np.ndarray, score: np.ndarray, cell: int, budget: int) -> np.ndarray:
    """Indices of up to ``budget`` points: the best of every grid cell first, then the strongest rest.

    Ties in score go to the lower index. The best of each cell is its first point in score order,
    found with one ``minimum.at`` over the cells instead of a second sort."""
    if len(pts) <= budget:
        return np.arange(len(pts))
    order = np.argsort(-score, kind="stable")
    gx = (pts[:, 0] // cell).astype(np.int64)
    cid = (pts[:, 1] // cell).astype(np.int64) * (int(gx.max()) + 1) + gx
    rank_first = np.full(int(cid.max()) + 1, len(pts))
    np.minimum.at(rank_first, cid[order], np.arange(len(pts)))
    best = np.sort(rank_first[rank_first < len(pts)])[:budget]
    if len(best) < budget:
        rest = np.ones(len(order), bool)
        rest[best] = False
        best = np.r_[best, np.flatnonzero(rest)[: budget - len(best)]]
    return order[best]


class OrbExtractor:
    """Grid-spread FAST + ORB descriptors on an image pyramid (see module doc)."""

    def __init__(self, camera: Camera, cfg: VoConfig) -> None:
        import cv2  # in the function: OpenCV loads only when the VO runs
        self.camera = camera
        self.cfg = cfg
        self.budgets = _level_budgets(cfg)
        self.scales = cfg.scale_factor ** np.arange(cfg.n_levels)
        self.fast = cv2.FastFeatureDetector_create(threshold=cfg.fast_threshold, nonmaxSuppression=True)
        self.fast_strong = cv2.FastFeatureDetector_create(threshold=max(_FAST_STRONG_THRESHOLD, cfg.fast_threshold),
                                                          nonmaxSuppression=True)
        self.orb = cv2.ORB_create(nfeatures=cfg.n_features, scaleFactor=cfg.scale_factor,
                                  nlevels=cfg.n_levels, edgeThreshold=cfg.edge_px, patchSize=31)
        # per level: did the strong corners fill the budget's cells on the last frame (speed only)
        self._strong_first = np.zeros(cfg.n_levels, bool)

    @property
    def strong_first_levels(self) -> np.ndarray:
        """Per level: will the next frame try the strong FAST threshold first (a copy)."""
        return self._strong_first.copy()

    def _corners(self, level: np.ndarray, fast) -> tuple[np.ndarray, np.ndarray]:
        """FAST corners inside the border: (pixel (n,2) float32, score (n,) float32), raster order."""
        import cv2  # in the function: OpenCV loads only when the VO runs
        found = fast.detect(level)
        if not found:
            return np.zeros((0, 2), np.float32), np.zeros(0, np.float32)
        pts = cv2.KeyPoint_convert(found)
        score = np.fromiter((k.response for k in found), np.float32, len(found))
        e = self.cfg.edge_px
        h, w = level.shape
        ok = (pts[:, 0] >= e) & (pts[:, 1] >= e) & (pts[:, 0] < w - e) & (pts[:, 1] < h - e)
        return pts[ok], score[ok]

    def _n_cells(self, pts: np.ndarray) -> int:
        c = self.cfg.grid_cell_px
        return len(np.unique((pts[:, 1] // c).astype(np.int64) * 100000 + (pts[:, 0] // c).astype(np.int64)))

    def _level_corners(self, img: np.ndarray, lv: int) -> tuple[np.ndarray, np.ndarray] | None:
        """Grid-spread FAST corners of pyramid level ``lv``: (uv at level 0 (n,2) float32, score (n,)).

        The corners at the strong threshold are exactly those of the low threshold with a score at
        least as high (the FAST score does not depend on the threshold, and non-maximum suppression
        only compares a corner with stronger ones). So when they fill at least ``budget`` cells, every
        pick of ``spread_over_grid`` (the best corner of the ``budget`` strongest cells) is among them, in the
        same order: the low-threshold pass is skipped. It is tried on a level when the last frame's
        strong corners filled enough cells there."""
        import cv2  # in the function: OpenCV loads only when the VO runs
        cfg = self.cfg
        level = img
        if lv > 0:
            s = self.scales[lv]
            level = cv2.resize(img, (int(round(img.shape[1] / s)), int(round(img.shape[0] / s))),
                               interpolation=cv2.INTER_LINEAR)
        h, w = level.shape
        if min(h, w) <= 2 * cfg.edge_px + 2:
            return None
        budget = int(self.budgets[lv])
        pts = None
        if self._strong_first[lv]:
            pts, score = self._corners(level, self.fast_strong)
            if self._n_cells(pts) < budget:
                pts = None
        if pts is None:
            pts, score = self._corners(level, self.fast)
            strong = score >= self.fast_strong.getThreshold()
            self._strong_first[lv] = self._n_cells(pts[strong]) >= budget
        keep = spread_over_grid(pts, score, cfg.grid_cell_px, budget)
        # level pixel centre i lies at (i + 0.5) * s - 0.5 in the full image (cv2.resize)
        scale_xy = np.array([img.shape[1] / w, img.shape[0] / h])
        uv = ((pts[keep].astype(np.float64) + 0.5) * scale_xy - 0.5).astype(np.float32)
        return uv, score[keep]

    def extract(self, image: np.ndarray) -> Features:
        import cv2  # in the function: OpenCV loads only when the VO runs
        cfg = self.cfg
        img = image if image.dtype == np.uint8 else np.clip(image, 0, 255).astype(np.uint8)
        uv_l, score_l, octave_l = [], [], []
        for lv in range(cfg.n_levels):
            found = self._level_corners(img, lv)
            if found is None:
                break
            uv_l.append(found[0])
            score_l.append(found[1])
            octave_l.append(np.full(len(found[0]), lv))
        uv = np.concatenate(uv_l) if uv_l else np.zeros((0, 2), np.float32)
        if len(uv) == 0:
            return _no_features()
        # one cv2.KeyPoint list per level (KeyPoint_convert), in level order: ORB.compute then keeps
        # the order and, the corners lying inside its border, every keypoint
        kps = []
        for lv, part in enumerate(uv_l):
            if len(part):
                kps += cv2.KeyPoint_convert(part, size=31.0 * float(self.scales[lv]), response=1.0, octave=lv)
        kps_out, desc = self.orb.compute(img, kps)
        if desc is None or not kps_out:
            return _no_features()
        octave, score = np.concatenate(octave_l), np.concatenate(score_l).astype(float)
        if len(kps_out) != len(uv) or not np.array_equal(cv2.KeyPoint_convert(kps_out), uv):
            # ORB.compute dropped or reordered keypoints (not seen with OpenCV 5.1): find each one
            where = {(int(o), float(x), float(y)): i for i, (o, (x, y)) in enumerate(zip(octave, uv))}
            idx = np.array([where[(k.octave, k.pt[0], k.pt[1])] for k in kps_out], dtype=int)
            uv, octave, score = uv[idx], octave[idx], score[idx]
        uv = uv.astype(float)
        xy = self.camera.undistort_pixels(uv) if self.camera.is_distorted else uv.copy()
        return Features(uv, xy, octave, score, desc)


def _no_features() -> Features:
    empty = np.zeros((0, 2))
    return Features(empty, empty, np.zeros(0, int), np.zeros(0), np.zeros((0, 32), np.uint8))
