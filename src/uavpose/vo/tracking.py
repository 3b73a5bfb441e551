"""The monocular VO: per-frame tracking of an ORB-SLAM-style map (docs/design.md sections 1, 3.4, 7).

Each frame: extract grid-spread ORB features; before a map exists, try the two-view initializer
against a reference frame; afterwards predict the pose with a constant-velocity model, match by
projection search against the map, optimise the pose (Huber, outlier rounds), fall back to PnP +
RANSAC when that fails, refine against the map with a narrow search, then decide on a keyframe
(local mapping and local BA run on keyframes only). After ``max_lost_frames`` failed frames the
map is dropped and a new one is initialised: a new *segment* with its own frame V and scale.
Poses are returned as T_VC (camera in V = the segment's first keyframe, VO units).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
from scipy.spatial import cKDTree

from ..dataset import CameraModel
from ..geometry import pose_inv, so3_exp, so3_log
from . import mapping
from .camera import Camera
from .config import VoConfig
from .features import Features, OrbExtractor
from .geom import camera_centre, optimize_pose, transform
from .gyro import GyroPrior
from .init import two_view
from .map import Map
from .matching import match_ratio, search_by_projection

log = logging.getLogger(__name__)


class TrackingState(IntEnum):
    NOT_INITIALIZED = 0
    OK = 1
    LOST = 2


@dataclass(frozen=True)
class VoFrameResult:
    """Outcome of one frame. ``T_VC`` is None unless ``state`` is OK."""

    t_s: float
    frame_index: int
    state: TrackingState
    T_VC: np.ndarray | None
    segment: int  # map segment id (-1 before the first map)
    n_tracked: int  # inlier map points of the pose
    inlier_ratio: float  # inliers / matches
    is_keyframe: bool = False
    timings_ms: dict[str, float] = field(default_factory=dict)


def _scaled_motion(T: np.ndarray, fraction: float) -> np.ndarray:
    """A fraction of a relative motion (rotation vector and translation scaled), for the velocity."""
    out = np.eye(4)
    out[:3, :3] = so3_exp(so3_log(T[:3, :3]) * fraction)
    out[:3, 3] = T[:3, 3] * fraction
    return out


def _ideal_bounds(cam: Camera) -> tuple[float, float, float, float]:
    """Bounding box of the raw image border mapped into the ideal (undistorted) image."""
    w, h = cam.width, cam.height
    s = np.linspace(0, 1, 50)
    border = np.concatenate([np.column_stack([s * w, 0 * s]), np.column_stack([s * w, 0 * s + h]),
                             np.column_stack([0 * s, s * h]), np.column_stack([0 * s + w, s * h])])
    xy = cam.undistort_pixels(border) if cam.is_distorted else border
    return float(xy[:, 0].min()), float(xy[:, 1].min()), float(xy[:, 0].max()), float(xy[:, 1].max())


class VisualOdometry:
    """Monocular VO over a stream of grey images. See the module docstring."""

    def __init__(self, camera: CameraModel | Camera, config: VoConfig | None = None,
                 gyro: GyroPrior | None = None) -> None:
        self.cam = camera if isinstance(camera, Camera) else Camera.from_model(camera)
        self.cfg = config or VoConfig()
        self.K = self.cam.K
        self.extractor = OrbExtractor(self.cam, self.cfg)
        self.bounds = _ideal_bounds(self.cam)
        self.map: Map | None = None
        self.segment = -1
        self.frame_index = -1
        self.gyro = gyro  # rotation prior: search and optimisation starts only (module gyro)
        self._ref: tuple[Features, int, float] | None = None
        self._T_last: np.ndarray | None = None
        self._t_last = 0.0  # time of the last tracked pose [s]
        self._t_prev_frame: float | None = None  # time of the previous frame, tracked or not [s]
        self._velocity: np.ndarray | None = None
        self._history: list[tuple[int, np.ndarray]] = []  # (frame index, T_CW) of the last tracked frames
        self._lost = 0
        self._last_kf_frame = 0
        self._ref_kf_id = 0

    # ------------------------------------------------------------------ public
    @property
    def state(self) -> TrackingState:
        if self.map is None:
            return TrackingState.NOT_INITIALIZED
        return TrackingState.LOST if self._lost else TrackingState.OK

    def process(self, t_s: float, image: np.ndarray) -> VoFrameResult:
        """Track one grey image (uint8 H x W) taken at ``t_s``.

        A frame of another size than the camera's is not used; it, and a gap of more than
        ``max_frame_gap_s`` since the previous frame, ends the map: a warning names the frame and
        the next map is a new segment (re-initialised with the same rules)."""
        self.frame_index += 1
        timings: dict[str, float] = {}
        problem, usable = self._input_problem(t_s, image)
        self._t_prev_frame = t_s
        if problem is not None:
            log.warning("VO frame %d at %.3f s: %s; the map is dropped, a new segment starts", self.frame_index, t_s,
                        problem)
            self._drop_map()
            if not usable:
                return VoFrameResult(t_s, self.frame_index, TrackingState.NOT_INITIALIZED, None, self.segment, 0, 0.0,
                                     timings_ms=timings)
        t0 = time.perf_counter()
        feats = self.extractor.extract(image)
        timings["extract"] = (time.perf_counter() - t0) * 1e3
        if self.map is None:
            return self._initialize(t_s, feats, timings)
        return self._track(t_s, feats, timings)

    def _input_problem(self, t_s: float, image: np.ndarray) -> tuple[str | None, bool]:
        """What ends the map (None: nothing) and whether the frame itself can still start a new one."""
        shape = np.shape(image)
        if len(shape) != 2 or shape != (self.cam.height, self.cam.width):
            size = f"{shape[1]}x{shape[0]}" if len(shape) >= 2 else str(shape)
            return f"{size} px, not the camera's {self.cam.width}x{self.cam.height} (frame not used)", False
        gap = t_s - self._t_prev_frame if self._t_prev_frame is not None else 0.0
        if (self.map is not None or self._ref is not None) and gap > self.cfg.max_frame_gap_s:
            return f"{gap:.2f} s since the previous frame (more than max_frame_gap_s {self.cfg.max_frame_gap_s} s)", True
        return None, True

    def _drop_map(self) -> None:
        self.map = None
        self._ref = None
        self._lost = 0
        self._velocity = None
        self._history = []

    # ------------------------------------------------------------------ initialization
    def _initialize(self, t_s: float, feats: Features, timings: dict) -> VoFrameResult:
        cfg = self.cfg
        t0 = time.perf_counter()
        ok = False
        if self._ref is None or len(self._ref[0]) < cfg.init_min_features:
            self._ref = (feats, self.frame_index, t_s) if len(feats) >= cfg.init_min_features else None
        else:
            R21 = self._gyro_R21(self._ref[2], t_s)
            res, n_matches = two_view(self._ref[0], feats, self.K, cfg, rng_seed=self.frame_index, R21_prior=R21)
            if res is not None:
                ok = self._create_map(t_s, feats, res)
            if not ok and (n_matches < cfg.init_min_matches or
                           self.frame_index - self._ref[1] > cfg.init_max_reference_age):
                self._ref = (feats, self.frame_index, t_s)
        timings["init"] = (time.perf_counter() - t0) * 1e3
        if not ok:
            return VoFrameResult(t_s, self.frame_index, TrackingState.NOT_INITIALIZED, None, self.segment, 0, 0.0,
                                 timings_ms=timings)
        T_VC = pose_inv(self._T_last)
        n = int((self.map.keyframe_list()[-1].mp_ids >= 0).sum())
        return VoFrameResult(t_s, self.frame_index, TrackingState.OK, T_VC, self.segment, n, 1.0, True, timings)

    def _create_map(self, t_s: float, feats: Features, res) -> bool:
        cfg = self.cfg
        ref_feats, ref_index, _ = self._ref
        m = Map()
        n1 = np.full(len(ref_feats), -1)
        n2 = np.full(len(feats), -1)
        kf0 = m.add_keyframe(ref_index, float("nan"), np.eye(4), ref_feats, n1)
        kf1 = m.add_keyframe(self.frame_index, t_s, res.T21, feats, n2)
        ids = m.add_points(res.p_C1, feats.desc[res.idx2], feats.octave[res.idx2],
                           -res.T21[:3, :3].T @ res.T21[:3, 3], kf1.id, self.frame_index)
        m.add_observation(kf0, res.idx1, ids)
        m.add_observation(kf1, res.idx2, ids)
        mapping.local_ba(m, self.K, cfg)
        # ORB-SLAM: median depth of the first keyframe's points = 1 unit
        alive = m.alive_ids()
        if len(alive) < cfg.init_min_triangulated:
            return False
        depth = np.median(transform(kf0.T_CW, m.p_W[alive])[:, 2])
        if not np.isfinite(depth) or depth <= 0:
            return False
        m.p_W[: m.size] /= depth
        kf1.T_CW[:3, 3] /= depth
        self.map = m
        self.segment += 1
        self._T_last = kf1.T_CW.copy()
        self._t_last = t_s
        self._velocity = _scaled_motion(kf1.T_CW, 1.0 / max(self.frame_index - ref_index, 1))
        self._history = [(self.frame_index, kf1.T_CW.copy())]
        self._lost = 0
        self._last_kf_frame = self.frame_index
        self._ref_kf_id = kf1.id
        self._ref = None
        return True

    # ------------------------------------------------------------------ tracking
    def _sigma2(self, octave: np.ndarray) -> np.ndarray:
        return mapping.level_sigma2(self.cfg, octave)

    def _search_and_optimize(self, T: np.ndarray, ids: np.ndarray, feats: Features, tree: cKDTree, radius: float):
        m, cfg = self.map, self.cfg
        levels = (m.octave[ids], m.ref_dist[ids], cfg.scale_factor, cfg.n_levels) if cfg.predict_level else None
        if cfg.radius_by_level:
            radius = radius * cfg.scale_factor ** m.octave[ids].astype(float)
        q, k, vis = search_by_projection(T, self.K, m.p_W[ids], m.desc[ids], feats, tree, self.bounds, radius,
                                         cfg.max_hamming, cfg.match_ratio, levels)
        if len(q) < 6:
            return T, q, k, np.zeros(len(q), bool), vis
        T2, inl = optimize_pose(T, self.K, m.p_W[ids[q]], feats.xy[k], 1.0 / self._sigma2(feats.octave[k]))
        return T2, q, k, inl, vis

    def _pnp(self, T_guess: np.ndarray, ids: np.ndarray, feats: Features):
        """PnP + RANSAC on descriptor matches with the map points visible from the last pose."""
        import cv2  # in the function: OpenCV loads only when the VO runs
        m, cfg = self.map, self.cfg
        p_C = transform(T_guess, m.p_W[ids])
        cand = ids[p_C[:, 2] > 0]
        if len(cand) < cfg.min_tracked:
            return None
        q, k = match_ratio(m.desc[cand], feats.desc, 0.8, cfg.max_hamming)
        if len(q) < cfg.min_tracked:
            return None
        rvec, _ = cv2.Rodrigues(T_guess[:3, :3])
        ok, rvec, tvec, inl = cv2.solvePnPRansac(m.p_W[cand[q]].astype(np.float64), feats.xy[k].astype(np.float64),
                                                 self.K, None, rvec.copy(), T_guess[:3, 3].copy().reshape(3, 1),
                                                 useExtrinsicGuess=False, iterationsCount=cfg.pnp_iterations,
                                                 reprojectionError=cfg.pnp_reprojection_px, confidence=0.99,
                                                 flags=cv2.SOLVEPNP_EPNP)
        if not ok or inl is None or len(inl) < cfg.min_tracked:
            return None
        T = np.eye(4)
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        return T

    def _track(self, t_s: float, feats: Features, timings: dict) -> VoFrameResult:
        m, cfg = self.map, self.cfg
        t0 = time.perf_counter()
        T_pred = self._predict(t_s)
        ids = m.alive_ids()
        tree = cKDTree(feats.xy) if len(feats) else None
        n_in, n_match, q, k, inl, vis = 0, 0, np.zeros(0, int), np.zeros(0, int), np.zeros(0, bool), None
        if tree is not None and len(ids):
            radius = cfg.search_radius_px * (1 + self._lost)
            T, q, k, inl, vis = self._search_and_optimize(T_pred, ids, feats, tree, radius)
            if inl.sum() < cfg.min_tracked:
                T, q, k, inl, vis = self._search_and_optimize(T_pred, ids, feats, tree, cfg.search_radius_wide_px)
            timings["track"] = (time.perf_counter() - t0) * 1e3
            t1 = time.perf_counter()
            if inl.sum() < cfg.min_tracked:
                T_pnp = self._pnp(T_pred, ids, feats)
                if T_pnp is not None:
                    T = T_pnp
                    inl = np.zeros(len(q), bool)  # the refinement below replaces the failed search
            # refine against the whole map with a narrow window around the optimised pose
            T2, q2, k2, inl2, vis2 = self._search_and_optimize(T, ids, feats, tree, cfg.search_radius_px / 3)
            if inl2.sum() >= inl.sum():
                T, q, k, inl, vis = T2, q2, k2, inl2, vis2
            timings["pose"] = (time.perf_counter() - t1) * 1e3
            n_in, n_match = int(inl.sum()), len(q)
        if n_in < cfg.min_tracked:
            return self._lose(t_s, timings)
        m.n_visible[ids[vis]] += 1
        m.n_found[ids[q[inl]]] += 1
        m.last_seen[ids[q[inl]]] = self.frame_index
        mp_ids = np.full(len(feats), -1)
        mp_ids[k[inl]] = ids[q[inl]]
        is_kf = self._need_keyframe(n_in)
        if is_kf:
            T = self._insert_keyframe(t_s, T, feats, mp_ids, timings)
        self._velocity = self._update_velocity(T)
        self._T_last = T
        self._t_last = t_s
        self._lost = 0
        return VoFrameResult(t_s, self.frame_index, TrackingState.OK, pose_inv(T), self.segment, n_in,
                             n_in / max(n_match, 1), is_kf, timings)

    def _gyro_R21(self, t1_s: float, t2_s: float) -> np.ndarray | None:
        """The gyro's ``R_C2C1`` (view 1 at ``t1_s`` into view 2's frame), None without a gyro."""
        g = self.gyro
        if g is None or not (g.covers(t1_s) and g.covers(t2_s)):
            return None
        return g.rotation(t1_s, t2_s).T

    def _predict(self, t_s: float) -> np.ndarray:
        """The pose the search starts from: the constant-velocity model; with a gyro its rotation
        is the gyro's since the last tracked frame and the camera centre moves on at the averaged
        velocity (a prediction only: the pose is then optimised on the images alone)."""
        T_cv = self._velocity @ self._T_last if self._velocity is not None else self._T_last.copy()
        R21 = self._gyro_R21(self._t_last, t_s)
        if R21 is None:
            return T_cv
        c_pred = camera_centre(T_cv)  # without a velocity T_cv is T_last
        T = np.eye(4)
        T[:3, :3] = R21 @ self._T_last[:3, :3]
        T[:3, 3] = -T[:3, :3] @ c_pred
        return T

    def _update_velocity(self, T: np.ndarray) -> np.ndarray | None:
        """Per-frame motion averaged over the last ``velocity_frames`` frames.

        The one-frame constant-velocity model predicts with twice the last pose error; where the pose
        is poorly conditioned (rotation against translation over a shallow scene) the optimum follows
        the prediction and that gain makes the error grow frame by frame. Averaging over n frames
        lowers the gain to 1 + 1/n."""
        if self._lost:
            self._history = []
        self._history = (self._history + [(self.frame_index, T.copy())])[-(self.cfg.velocity_frames + 1):]
        if len(self._history) < 2:
            return None
        (i0, T0), (i1, T1) = self._history[0], self._history[-1]
        return _scaled_motion(T1 @ pose_inv(T0), 1.0 / (i1 - i0))

    def _lose(self, t_s: float, timings: dict) -> VoFrameResult:
        self._lost += 1
        self._velocity = None
        self._history = []
        if self._lost > self.cfg.max_lost_frames:
            self._drop_map()
        return VoFrameResult(t_s, self.frame_index, TrackingState.LOST, None, self.segment, 0, 0.0, timings_ms=timings)

    # ------------------------------------------------------------------ keyframes
    def _need_keyframe(self, n_tracked: int) -> bool:
        m, cfg = self.map, self.cfg
        since = self.frame_index - self._last_kf_frame
        if since < cfg.kf_min_frames or n_tracked <= 15:
            return False
        ref = m.keyframes.get(self._ref_kf_id) or m.keyframe_list()[-1]
        _, ids = ref.observed()
        min_obs = 3 if len(m.keyframes) > 2 else 2
        n_ref = int((m.n_obs[ids] >= min_obs).sum())
        weak = n_tracked < cfg.kf_track_ratio * n_ref or n_tracked < cfg.kf_min_tracked_for_new
        return weak or since >= cfg.kf_max_frames

    def _insert_keyframe(self, t_s: float, T: np.ndarray, feats: Features, mp_ids: np.ndarray, timings: dict) -> np.ndarray:
        m, cfg = self.map, self.cfg
        t0 = time.perf_counter()
        kf = m.add_keyframe(self.frame_index, t_s, T, feats, mp_ids)
        mapping.triangulate_new_points(m, kf, self.K, cfg)
        mapping.fuse_into_neighbours(m, kf, self.K, cfg, self.bounds)
        timings["keyframe"] = (time.perf_counter() - t0) * 1e3
        t1 = time.perf_counter()
        if cfg.ba_every_keyframes > 0 and kf.id % cfg.ba_every_keyframes == 0:
            mapping.local_ba(m, self.K, cfg)
        timings["ba"] = (time.perf_counter() - t1) * 1e3
        t2 = time.perf_counter()
        mapping.cull_recent_points(m, kf, cfg)
        mapping.enforce_bounds(m, cfg)
        timings["keyframe"] += (time.perf_counter() - t2) * 1e3
        self._last_kf_frame = self.frame_index
        self._ref_kf_id = kf.id
        return kf.T_CW.copy()
