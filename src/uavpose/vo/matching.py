"""Descriptor matching: projection search (tracking), brute force with a ratio test (two-view
initialization, PnP fallback) and epipolar-constrained search (new map points). ORB-SLAM's
ORBmatcher, vectorised: a k-d tree gives the keypoints near each projection."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .features import Features, hamming
from .geom import project_K, transform


def unique_best(q: np.ndarray, t: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Indices into (q, t, d) keeping, for each train index t, only its lowest-distance match."""
    if len(q) == 0:
        return np.zeros(0, int)
    order = np.lexsort((d, t))
    _, first = np.unique(t[order], return_index=True)
    return np.sort(order[first])


def search_by_projection(T_CW: np.ndarray, K: np.ndarray, p_W: np.ndarray, desc: np.ndarray, feats: Features,
                         tree: cKDTree, bounds: tuple[float, float, float, float], radius: float,
                         max_hamming: int, ratio: float, levels: tuple | None = None,
                         k: int = 8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Match map points (p_W, desc) to keypoints by projecting with T_CW.

    ``levels`` = (reference octave, reference distance, scale factor, number of levels) per point
    predicts the pyramid level a point is seen at from its distance (ORB-SLAM's PredictScale);
    only keypoints within one level of it are candidates.

    ``radius`` [px] is a scalar or one value per point (ORB-SLAM widens it with the point's level).
    Returns (point index, keypoint index, visible mask over points): a point is *visible* when it
    projects in front of the camera inside ``bounds`` (xmin, ymin, xmax, ymax) of the ideal image.
    """
    n = len(p_W)
    none = (np.zeros(0, int), np.zeros(0, int), np.zeros(n, bool))
    if n == 0 or len(feats) == 0:
        return none
    p_C = transform(T_CW, p_W)
    front = p_C[:, 2] > 1e-6
    xy = np.full((n, 2), -1e9)
    xy[front] = project_K(K, p_C[front])
    x0, y0, x1, y1 = bounds
    vis = front & (xy[:, 0] >= x0) & (xy[:, 0] <= x1) & (xy[:, 1] >= y0) & (xy[:, 1] <= y1)
    pi = np.flatnonzero(vis)
    if len(pi) == 0:
        return none[0], none[1], vis
    kk = min(k, len(feats))
    r_pt = np.broadcast_to(np.asarray(radius, float), (n,))[pi]
    dist, idx = tree.query(xy[pi], k=kk, distance_upper_bound=float(r_pt.max()))
    if kk == 1:
        dist, idx = dist[:, None], idx[:, None]
    valid = (idx < len(feats)) & (dist <= r_pt[:, None])
    idx_c = np.where(valid, idx, 0)
    if levels is not None:
        ref_oct, ref_dist, sf, n_lv = levels
        dist = np.linalg.norm(p_C[pi], axis=1)
        pred = np.clip(np.round(ref_oct[pi] + np.log(ref_dist[pi] / np.maximum(dist, 1e-9)) / np.log(sf)), 0, n_lv - 1)
        valid &= np.abs(feats.octave[idx_c] - pred[:, None]) <= 1
    hd = hamming(desc[pi][:, None, :], feats.desc[idx_c]).astype(float)
    hd[~valid] = np.inf
    # the best and second-best distance; where they tie the ratio test fails, so argmin's choice
    # among equals never matters
    j = np.argmin(hd, axis=1)
    rows = np.arange(len(pi))
    best = hd[rows, j]
    second = np.partition(hd, 1, axis=1)[:, 1] if kk > 1 else np.full(len(pi), np.inf)
    ok = (best <= max_hamming) & (best < ratio * second)
    q = pi[ok]
    t = idx[rows, j][ok]
    d = best[ok]
    keep = unique_best(q, t, d)
    return q[keep], t[keep], vis


def match_ratio(desc_q: np.ndarray, desc_t: np.ndarray, ratio: float, max_hamming: int = 100,
                mask: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Brute-force Hamming matching with Lowe's ratio test and one match per train descriptor."""
    import cv2  # in the function: OpenCV loads only when the VO runs
    if len(desc_q) < 2 or len(desc_t) < 2:
        return np.zeros(0, int), np.zeros(0, int)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    knn = bf.knnMatch(desc_q, desc_t, k=2, mask=mask) if mask is not None else bf.knnMatch(desc_q, desc_t, k=2)
    q, t, d = [], [], []
    for m in knn:
        if len(m) == 0:
            continue
        if m[0].distance > max_hamming:
            continue
        if len(m) == 2 and m[0].distance >= ratio * m[1].distance:
            continue
        q.append(m[0].queryIdx)
        t.append(m[0].trainIdx)
        d.append(m[0].distance)
    q, t, d = np.array(q, int), np.array(t, int), np.array(d, float)
    keep = unique_best(q, t, d)
    return q[keep], t[keep]


def fundamental_from_poses(T1_CW: np.ndarray, T2_CW: np.ndarray, K: np.ndarray) -> np.ndarray:
    """F with x2^T F x1 = 0 for ideal pixels of cameras 1 and 2."""
    T21 = T2_CW @ np.linalg.inv(T1_CW)
    R, t = T21[:3, :3], T21[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    Kinv = np.linalg.inv(K)
    return Kinv.T @ tx @ R @ Kinv


def epipolar_mask(F: np.ndarray, xy1: np.ndarray, xy2: np.ndarray, max_px: np.ndarray) -> np.ndarray:
    """uint8 mask (n2, n1): keypoint 2 lies within max_px (per keypoint 2) of the epipolar line of 1."""
    h1 = np.column_stack([xy1, np.ones(len(xy1))])
    lines = (h1 @ F.T).astype(np.float32)  # (n1, 3): l2 = F x1
    h2 = np.column_stack([xy2, np.ones(len(xy2))]).astype(np.float32)
    num = np.abs(h2 @ lines.T)  # (n2, n1)
    den = np.hypot(lines[:, 0], lines[:, 1])
    return (num <= max_px.astype(np.float32)[:, None] * den[None, :]).view(np.uint8)
