"""Two-view map initialization (ORB-SLAM's Initializer): homography or fundamental matrix chosen by
R_H = S_H / (S_H + S_F) > 0.45, motion recovered from the chosen model, points triangulated with
parallax and reprojection checks; refused when no motion hypothesis is clearly the best or the
parallax is too small (so still or rotation-only views do not start a map)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import rotation_angle_deg
from . import ba
from .config import VoConfig
from .features import Features
from .geom import CHI2_1DOF, CHI2_2DOF, parallax_cos, project_K, transform, triangulate
from .matching import match_ratio


@dataclass
class TwoViewResult:
    T21: np.ndarray  # pose of view 1 in view 2's camera frame... i.e. T_C2C1 (|t| = 1)
    idx1: np.ndarray  # keypoint indices in view 1 of the triangulated points
    idx2: np.ndarray  # keypoint indices in view 2
    p_C1: np.ndarray  # (N,3) triangulated points in view 1's frame
    model: str  # "H" or "F"
    r_h: float
    parallax_deg: float


def _score_h(H: np.ndarray, x1: np.ndarray, x2: np.ndarray, inv_s2: np.ndarray) -> tuple[float, np.ndarray]:
    def transfer(A, a, b):
        h = np.column_stack([a, np.ones(len(a))]) @ A.T
        p = h[:, :2] / h[:, 2:3]
        return np.sum((p - b) ** 2, axis=1) * inv_s2

    try:
        Hinv = np.linalg.inv(H)
    except np.linalg.LinAlgError:
        return 0.0, np.zeros(len(x1), bool)
    c1 = transfer(H, x1, x2)
    c2 = transfer(Hinv, x2, x1)
    ok = (c1 < CHI2_2DOF) & (c2 < CHI2_2DOF)
    s = np.where(c1 < CHI2_2DOF, CHI2_2DOF - c1, 0).sum() + np.where(c2 < CHI2_2DOF, CHI2_2DOF - c2, 0).sum()
    return float(s), ok


def _score_f(F: np.ndarray, x1: np.ndarray, x2: np.ndarray, inv_s2: np.ndarray) -> tuple[float, np.ndarray]:
    h1 = np.column_stack([x1, np.ones(len(x1))])
    h2 = np.column_stack([x2, np.ones(len(x2))])
    l2 = h1 @ F.T
    l1 = h2 @ F
    num = np.sum(h2 * l2, axis=1)
    c2 = num**2 / np.maximum(l2[:, 0] ** 2 + l2[:, 1] ** 2, 1e-300) * inv_s2
    c1 = num**2 / np.maximum(l1[:, 0] ** 2 + l1[:, 1] ** 2, 1e-300) * inv_s2
    ok = (c1 < CHI2_1DOF) & (c2 < CHI2_1DOF)
    s = np.where(c1 < CHI2_1DOF, CHI2_2DOF - c1, 0).sum() + np.where(c2 < CHI2_1DOF, CHI2_2DOF - c2, 0).sum()
    return float(s), ok


def _check_rt(R: np.ndarray, t: np.ndarray, K: np.ndarray, x1: np.ndarray, x2: np.ndarray, inv_s2: np.ndarray):
    """Triangulate under motion (R, t) = T_C2C1 (ORB-SLAM CheckRT).

    Returns (good, triangulated, points in C1, cos parallax): *good* passes the reprojection check
    (4 sigma^2) in both views and lies in front of both unless its parallax is tiny; *triangulated*
    is good with a usable parallax (cos < 0.99998)."""
    T1 = np.eye(4)
    T2 = np.eye(4)
    T2[:3, :3], T2[:3, 3] = R, t
    p1 = triangulate(T1, T2, K, x1, x2)
    finite = np.isfinite(p1).all(axis=1)
    p1[~finite] = 0.0
    p2 = transform(T2, p1)
    cosp = parallax_cos(p1, np.zeros(3), -R.T @ t)
    wide = cosp < 0.99998
    front = finite & (((p1[:, 2] > 0) & (p2[:, 2] > 0)) | ~wide)
    e1 = np.full(len(x1), np.inf)
    e2 = np.full(len(x1), np.inf)
    z_ok = front & (np.abs(p1[:, 2]) > 1e-9) & (np.abs(p2[:, 2]) > 1e-9)
    e1[z_ok] = np.sum((project_K(K, p1[z_ok]) - x1[z_ok]) ** 2, axis=1) * inv_s2[z_ok]
    e2[z_ok] = np.sum((project_K(K, p2[z_ok]) - x2[z_ok]) ** 2, axis=1) * inv_s2[z_ok]
    good = z_ok & (e1 < 4.0) & (e2 < 4.0)
    return good, good & wide & (p1[:, 2] > 0) & (p2[:, 2] > 0), p1, cosp


def _refine(R: np.ndarray, t: np.ndarray, K: np.ndarray, x1: np.ndarray, x2: np.ndarray, inv_s2: np.ndarray):
    """Two-view bundle adjustment of a motion hypothesis (view 1 fixed, |t| = 1 afterwards).

    A homography fitted to the dominant plane, decomposed, gives a motion good to about a degree;
    the 2-sigma reprojection check of CheckRT then refuses many true points. ORB-SLAM lives with
    that; refining first lets the checks judge the motion rather than the plane fit."""
    T2 = np.eye(4)
    T2[:3, :3], T2[:3, 3] = R, t
    p = triangulate(np.eye(4), T2, K, x1, x2)
    ok = np.isfinite(p).all(axis=1) & (p[:, 2] > 0) & (transform(T2, p)[:, 2] > 0)
    if ok.sum() < 20:
        return R, t
    n = int(ok.sum())
    xy = np.vstack([x1[ok], x2[ok]])
    inv_sigma = np.sqrt(np.r_[inv_s2[ok], inv_s2[ok]])
    prob = ba.BaProblem(np.stack([np.eye(4), T2]), np.array([True, False]), p[ok], np.repeat([0, 1], n),
                        np.tile(np.arange(n), 2), xy, inv_sigma, K)
    T, _, _ = ba.solve_schur(prob, 2.45, 10)
    t_new = T[1, :3, 3]
    norm = np.linalg.norm(t_new)
    if not np.isfinite(T).all() or norm < 1e-9:
        return R, t
    return T[1, :3, :3], t_new / norm


def select_motion(cands, K, x1, x2, inv_s2, cfg: VoConfig, n_inliers: int, clear_ratio: float,
                  n_own: int | None = None):
    """Pick the motion hypothesis (R, unit t) of ``cands`` with the most good points among the ideal
    pixels x1, x2 (weights ``inv_s2``); refuse ambiguous or low-parallax ones.

    Returns (selection or None, the hypotheses ranked, whether the refusal was for ambiguity).
    Hypotheses that refine to the same motion as the best one are not a rival to it. The first
    ``n_own`` hypotheses are the images' own (all when None); a best one from the others (the gyro's)
    needs ``init_prior_min_parallax_deg``."""
    n_own = len(cands) if n_own is None else n_own
    results = []
    for k, (R, t) in enumerate(cands):
        good, tri, p, cosp = _check_rt(R, t, K, x1, x2, inv_s2)
        results.append((int(good.sum()), tri, p, cosp, R, t, k < n_own))
    results.sort(key=lambda r: -r[0])
    for i in range(min(2 if len(cands) <= 4 else 3, len(results))):
        if results[i][0] < cfg.init_min_triangulated:
            continue
        R, t = _refine(results[i][4], results[i][5], K, x1, x2, inv_s2)
        good, tri, p, cosp = _check_rt(R, t, K, x1, x2, inv_s2)
        results[i] = (int(good.sum()), tri, p, cosp, R, t, results[i][6])
    results.sort(key=lambda r: -r[0])
    best, same = results[0], [_same_motion(r, results[0]) for r in results[1:]]
    own = best[6] or any(r[6] for r, s in zip(results[1:], same) if s)
    results = [best] + [r for r, s in zip(results[1:], same) if not s]
    sel = _accept(best, cfg, n_inliers, None if own else cfg.init_prior_min_parallax_deg)
    if sel is None:
        return None, results, False
    if len(results) > 1 and results[1][0] > clear_ratio * results[0][0]:
        return None, results, True
    return sel, results, False


def _same_motion(a, b, rot_deg: float = 0.5, dir_deg: float = 5.0) -> bool:
    cos_t = float(np.clip(np.dot(a[5], b[5]) / max(np.linalg.norm(a[5]) * np.linalg.norm(b[5]), 1e-12), -1, 1))
    return rotation_angle_deg(a[4], b[4]) < rot_deg and np.degrees(np.arccos(cos_t)) < dir_deg


def _accept(result, cfg: VoConfig, n_inliers: int, min_parallax_deg: float | None = None):
    """ORB-SLAM's rule on one hypothesis: enough good points (and 90 % of the model's inliers),
    enough triangulated, and the 50th largest parallax at least ``min_parallax_deg`` (None:
    ``init_min_parallax_deg``)."""
    n_good, tri, p, cosp, R, t = result[:6]
    if n_good < max(cfg.init_min_triangulated, 0.9 * n_inliers) or tri.sum() < cfg.init_min_triangulated:
        return None
    par = np.degrees(np.arccos(np.clip(np.sort(cosp[tri]), -1.0, 1.0)))  # descending parallax
    par_deg = float(par[min(50, len(par) - 1)])
    if par_deg < (cfg.init_min_parallax_deg if min_parallax_deg is None else min_parallax_deg):
        return None
    return R, t, tri, p, par_deg


def _agrees_with_one(R: np.ndarray, t: np.ndarray, pair: list, rot_deg: float = 0.5, dir_deg: float = 5.0) -> bool:
    """The motion (R, t) is close to exactly one of the two ambiguous homography motions."""
    close = []
    for r in pair:
        cos_t = float(np.clip(np.dot(t, r[5]) / max(np.linalg.norm(t) * np.linalg.norm(r[5]), 1e-12), -1, 1))
        close.append(rotation_angle_deg(R, r[4]) < rot_deg and np.degrees(np.arccos(cos_t)) < dir_deg)
    return sum(close) == 1


def derotated_flow(K: np.ndarray, R21: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> np.ndarray:
    """Pixel distance of x2 from x1 moved by the rotation R21 alone (the flow a translation made)."""
    h = np.column_stack([x1, np.ones(len(x1))]) @ (K @ R21 @ np.linalg.inv(K)).T
    return np.linalg.norm(h[:, :2] / h[:, 2:3] - x2, axis=1)


def two_view(f1: Features, f2: Features, K: np.ndarray, cfg: VoConfig, rng_seed: int = 0,
             R21_prior: np.ndarray | None = None) -> tuple[TwoViewResult | None, int]:
    """Try to start a map from reference view f1 and current view f2 (ideal pixels).

    ``R21_prior``: the gyro's rotation of view 1 into view 2 (``R_C2C1``), or None. With it the
    "still" test is on the derotated flow (a rotation alone is still for a map: no parallax), a
    hypothesis (the prior's rotation, the translation of the epipolar constraint under it) joins
    the fundamental matrix's, and it breaks the tie between a homography's two motions; the motion
    is then refined and judged on the images alone (the prior is never in a cost).
    Returns (result or None, number of two-view matches); few matches tell the caller to replace
    the reference view (ORB-SLAM restarts its initializer below 100)."""
    if len(f1) < cfg.init_min_features or len(f2) < cfg.init_min_features:
        return None, 0
    i1, i2 = match_ratio(f1.desc, f2.desc, cfg.init_ratio)
    if len(i1) == 0:
        return None, 0
    flow = np.linalg.norm(f1.xy[i1] - f2.xy[i2], axis=1)
    near = flow <= cfg.init_max_disparity_px
    i1, i2, flow = i1[near], i2[near], flow[near]
    n_matches = len(i1)
    if R21_prior is not None and n_matches:
        flow = derotated_flow(K, R21_prior, f1.xy[i1], f2.xy[i2])
    if n_matches < cfg.init_min_matches or np.median(flow) < cfg.init_min_median_flow_px:
        return None, n_matches
    res = _two_view_model(f1, f2, K, cfg, i1, i2, rng_seed, R21_prior)
    return res, n_matches


def _prior_hypotheses(R21: np.ndarray, K: np.ndarray, x1: np.ndarray, x2: np.ndarray) -> list:
    """(R21, +-t): t the least-squares null vector of the epipolar constraint under the rotation
    R21, t . (R21 x1 x x2) = 0 over normalised rays (the seed of a motion hypothesis)."""
    Kinv = np.linalg.inv(K)
    r1 = np.column_stack([x1, np.ones(len(x1))]) @ (R21 @ Kinv).T
    r2 = np.column_stack([x2, np.ones(len(x2))]) @ Kinv.T
    A = np.cross(r1, r2)
    A /= np.maximum(np.linalg.norm(A, axis=1, keepdims=True), 1e-12)
    if len(A) < 8:
        return []
    t = np.linalg.svd(A)[2][-1]
    return [(R21.copy(), t), (R21.copy(), -t)]


def _closest_to_prior(ranked: list, R21: np.ndarray, margin_deg: float = 0.3):
    """Of the two best-ranked hypotheses, the one whose rotation is clearly nearer the prior."""
    d = [rotation_angle_deg(r[4], R21) for r in ranked[:2]]
    if len(d) < 2 or abs(d[0] - d[1]) < margin_deg:
        return None
    return ranked[int(np.argmin(d))]


def _two_view_model(f1: Features, f2: Features, K: np.ndarray, cfg: VoConfig, i1: np.ndarray, i2: np.ndarray,
                    rng_seed: int, R21: np.ndarray | None = None) -> TwoViewResult | None:
    import cv2  # in the function: OpenCV loads only when the VO runs
    x1, x2 = f1.xy[i1], f2.xy[i2]
    s2 = (cfg.pixel_sigma * cfg.scale_factor ** f2.octave[i2]) ** 2
    inv_s2 = 1.0 / s2
    cv2.setRNGSeed(rng_seed)
    th = float(np.sqrt(CHI2_2DOF)) * cfg.pixel_sigma
    H, _ = cv2.findHomography(x1, x2, cv2.RANSAC, th, maxIters=200)
    F, _ = cv2.findFundamentalMat(x1, x2, cv2.FM_RANSAC, float(np.sqrt(CHI2_1DOF)) * cfg.pixel_sigma, 0.99, 200)
    if H is None or F is None or F.shape != (3, 3):
        return None
    sh, okh = _score_h(H, x1, x2, inv_s2)
    sf, okf = _score_f(F, x1, x2, inv_s2)
    if sh + sf <= 0:
        return None
    r_h = sh / (sh + sf)
    E = K.T @ F @ K
    R1, R2, t = cv2.decomposeEssentialMat(E)
    cands_f = [(R1, t.ravel()), (R1, -t.ravel()), (R2, t.ravel()), (R2, -t.ravel())]
    n_own = len(cands_f)  # the essential matrix's four; the gyro's two follow
    if R21 is not None:
        cands_f += _prior_hypotheses(R21, K, x1[okf], x2[okf])
    if r_h > cfg.init_rh_threshold:
        model, ok = "H", okh
        n, Rs, ts, _ = cv2.decomposeHomographyMat(H, K)
        cands = [(Rs[k], ts[k].ravel() / max(np.linalg.norm(ts[k]), 1e-12)) for k in range(n)]
        sel, ranked, ambiguous = select_motion(cands, K, x1[ok], x2[ok], inv_s2[ok], cfg, int(ok.sum()), 0.75)
        if sel is None and ambiguous:
            # A plane seen from two views has two valid motions. ORB-SLAM waits; with some 3-D structure
            # the fundamental matrix picks one: accept its motion only when it is one of the two.
            sel_f, _, _ = select_motion(cands_f, K, x1[okf], x2[okf], inv_s2[okf], cfg, int(okf.sum()), 0.7, n_own)
            if sel_f is not None and _agrees_with_one(sel_f[0], sel_f[1], ranked[:2]):
                model, ok, sel = "F", okf, sel_f
            elif R21 is not None and (best := _closest_to_prior(ranked, R21)) is not None:
                sel = _accept(best, cfg, int(ok.sum()))
    else:
        model, ok = "F", okf
        sel, _, _ = select_motion(cands_f, K, x1[ok], x2[ok], inv_s2[ok], cfg, int(ok.sum()), 0.7, n_own)
    if sel is None:
        return None
    R, t, keep, p, par_deg = sel
    T21 = np.eye(4)
    T21[:3, :3], T21[:3, 3] = R, t
    sel_i1, sel_i2 = i1[ok][keep], i2[ok][keep]
    return TwoViewResult(T21, sel_i1, sel_i2, p[keep], model, float(r_h), par_deg)
