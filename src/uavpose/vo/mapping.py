"""Local mapping on each new keyframe (ORB-SLAM's LocalMapping, without loop closing): new points
by epipolar search against the previous keyframes, culling of recent points, local BA over a
sliding window, and the bounds on keyframes and map points (the paper's modified ORB-SLAM)."""

from __future__ import annotations

import numpy as np

from . import ba
from .config import VoConfig
from .geom import CHI2_2DOF, camera_centre, parallax_cos, reprojection_chi2, transform, triangulate
from .map import Keyframe, Map
from scipy.spatial import cKDTree

from .matching import epipolar_mask, fundamental_from_poses, match_ratio, search_by_projection


def level_sigma2(cfg: VoConfig, octave: np.ndarray) -> np.ndarray:
    return (cfg.pixel_sigma * cfg.scale_factor ** octave.astype(float)) ** 2


def triangulate_new_points(m: Map, kf: Keyframe, K: np.ndarray, cfg: VoConfig) -> int:
    """Match kf's free keypoints with those of its previous keyframes along epipolar lines and add
    the points that pass depth, parallax and reprojection checks. Returns the number added."""
    added = 0
    kfs = [k for k in m.keyframe_list() if k.id != kf.id][-cfg.triangulation_neighbours:]
    cos_min = np.cos(np.radians(cfg.triangulation_min_parallax_deg))
    c2 = camera_centre(kf.T_CW)
    for nb in reversed(kfs):
        c1 = camera_centre(nb.T_CW)
        kp_nb, mp_nb = nb.observed()
        if len(kp_nb) > 10:
            depth = np.median(transform(nb.T_CW, m.p_W[mp_nb])[:, 2])
            if np.linalg.norm(c2 - c1) / max(depth, 1e-9) < 0.01:
                continue
        free2 = np.flatnonzero(kf.mp_ids < 0)
        free1 = np.flatnonzero(nb.mp_ids < 0)
        if len(free1) < 8 or len(free2) < 8:
            continue
        F = fundamental_from_poses(nb.T_CW, kf.T_CW, K)
        s2 = level_sigma2(cfg, kf.feats.octave[free2])
        mask = epipolar_mask(F, nb.feats.xy[free1], kf.feats.xy[free2], np.sqrt(CHI2_2DOF * s2))
        q, t = match_ratio(kf.feats.desc[free2], nb.feats.desc[free1], 0.8, 50, mask)
        if len(q) == 0:
            continue
        i2, i1 = free2[q], free1[t]
        p = triangulate(nb.T_CW, kf.T_CW, K, nb.feats.xy[i1], kf.feats.xy[i2])
        ok = np.isfinite(p).all(axis=1)
        p[~ok] = 0.0
        ok &= parallax_cos(p, c1, c2) < cos_min
        ok &= transform(nb.T_CW, p)[:, 2] > 0
        ok &= transform(kf.T_CW, p)[:, 2] > 0
        ok &= reprojection_chi2(nb.T_CW, K, p, nb.feats.xy[i1], 1 / level_sigma2(cfg, nb.feats.octave[i1])) < CHI2_2DOF
        ok &= reprojection_chi2(kf.T_CW, K, p, kf.feats.xy[i2], 1 / level_sigma2(cfg, kf.feats.octave[i2])) < CHI2_2DOF
        if not ok.any():
            continue
        ids = m.add_points(p[ok], kf.feats.desc[i2[ok]], kf.feats.octave[i2[ok]], c2, kf.id, kf.frame_index)
        m.add_observation(kf, i2[ok], ids)
        m.add_observation(nb, i1[ok], ids)
        added += int(ok.sum())
    return added


def fuse_into_neighbours(m: Map, kf: Keyframe, K: np.ndarray, cfg: VoConfig, bounds) -> int:
    """Half of ORB-SLAM's SearchInNeighbors: the map points of the new keyframe are projected into
    the previous ``ba_window`` keyframes and matched with their free keypoints, so that points gain
    the observations that keep the scale consistent along the window. Returns observations added."""
    kp, ids = kf.observed()
    added = 0
    if len(ids) == 0:
        return 0
    for nb in [k for k in m.keyframe_list() if k.id != kf.id][-cfg.ba_window:]:
        free = np.flatnonzero(nb.mp_ids < 0)
        seen = np.zeros(m.size, bool)
        seen[nb.observed()[1]] = True
        cand = ids[~seen[ids]]
        if len(free) < 4 or len(cand) == 0:
            continue
        sub = _subset(nb.feats, free)
        tree = cKDTree(sub.xy)
        levels = (m.octave[cand], m.ref_dist[cand], cfg.scale_factor, cfg.n_levels) if cfg.predict_level else None
        q, t, _ = search_by_projection(nb.T_CW, K, m.p_W[cand], m.desc[cand], sub, tree, bounds,
                                       cfg.fuse_radius_px, cfg.fuse_max_hamming, 0.8, levels)
        if len(q) == 0:
            continue
        chi2 = reprojection_chi2(nb.T_CW, K, m.p_W[cand[q]], sub.xy[t], 1 / level_sigma2(cfg, sub.octave[t]))
        ok = chi2 < CHI2_2DOF
        m.add_observation(nb, free[t[ok]], cand[q[ok]])
        added += int(ok.sum())
    return added


def _subset(f, idx):
    from .features import Features

    return Features(f.uv[idx], f.xy[idx], f.octave[idx], f.response[idx], f.desc[idx])


def cull_recent_points(m: Map, kf: Keyframe, cfg: VoConfig) -> int:
    """ORB-SLAM MapPointCulling: a recent point found in too few of its predicted views, or seen by
    at most two keyframes two keyframes after its creation, is dropped."""
    ids = m.alive_ids()
    age = kf.id - m.first_kf[ids]
    recent = age <= 3
    ratio = m.n_found[ids] / np.maximum(m.n_visible[ids], 1)
    bad = recent & ((ratio < cfg.cull_found_ratio) | ((age >= 2) & (m.n_obs[ids] <= 2)))
    m.remove_points(ids[bad])
    return int(bad.sum())


def local_ba(m: Map, K: np.ndarray, cfg: VoConfig) -> int:
    """Optimise the newest ``ba_window`` keyframes and their points (at most ``ba_max_points``, the
    most observed); keyframes outside the window that see those points are fixed (the oldest window
    keyframe too when there is none). Observations with chi2 > 5.991 afterwards are removed.
    Returns the number of removed observations."""
    kfs = m.keyframe_list()
    window = kfs[-cfg.ba_window:]
    pts = np.unique(np.concatenate([k.observed()[1] for k in window]))
    if len(pts) < 10:
        return 0
    if 0 < cfg.ba_max_points < len(pts):  # bounded work: the best-observed points, then the newest
        order = np.lexsort((-m.last_seen[pts], -m.n_obs[pts]))
        pts = np.sort(pts[order[: cfg.ba_max_points]])
    in_win = {k.id for k in window}
    outside = [k for k in kfs if k.id not in in_win and np.isin(k.observed()[1], pts).any()]
    cams = outside + window
    fixed = np.array([k.id not in in_win for k in cams])
    if not fixed.any():
        fixed[0] = True
    lut = np.full(m.size, -1)
    lut[pts] = np.arange(len(pts))
    cam_i, pt_i, xy, inv_s, src = [], [], [], [], []
    for ci, k in enumerate(cams):
        kp, ids = k.observed()
        sel = lut[ids] >= 0
        kp, ids = kp[sel], ids[sel]
        cam_i.append(np.full(len(kp), ci))
        pt_i.append(lut[ids])
        xy.append(k.feats.xy[kp])
        inv_s.append(1.0 / np.sqrt(level_sigma2(cfg, k.feats.octave[kp])))
        src.append(np.column_stack([np.full(len(kp), k.id), kp]))
    prob = ba.BaProblem(np.stack([k.T_CW for k in cams]), fixed, m.p_W[pts].copy(), np.concatenate(cam_i),
                        np.concatenate(pt_i), np.concatenate(xy), np.concatenate(inv_s), K)
    if cfg.ba_solver == "scipy":
        T, p, chi2 = ba.solve(prob, cfg.ba_huber_px, cfg.ba_max_nfev)
    else:
        T, p, chi2 = ba.solve_schur(prob, cfg.ba_huber_px, cfg.ba_iterations)
    for ci, k in enumerate(cams):
        if not fixed[ci]:
            k.T_CW = T[ci]
    m.p_W[pts] = p
    src_all = np.concatenate(src)
    bad = chi2 > CHI2_2DOF
    # points that ended up behind a camera that sees them are outliers too
    z = np.einsum("nij,nj->ni", T[prob.cam, :3, :3], p[prob.pt])[:, 2] + T[prob.cam, 2, 3]
    bad |= z <= 0
    for kid in np.unique(src_all[bad, 0]):
        sel = bad & (src_all[:, 0] == kid)
        m.remove_observations(m.keyframes[int(kid)], src_all[sel, 1])
    return int(bad.sum())


def enforce_bounds(m: Map, cfg: VoConfig) -> None:
    """Drop the oldest keyframes beyond ``max_keyframes`` and the least observed (then the least
    recently seen) points beyond ``max_map_points``."""
    while len(m.keyframes) > cfg.max_keyframes:
        m.remove_keyframe(min(m.keyframes))
    ids = m.alive_ids()
    extra = len(ids) - cfg.max_map_points
    if extra > 0:
        order = np.lexsort((m.last_seen[ids], m.n_obs[ids]))
        m.remove_points(ids[order[:extra]])
