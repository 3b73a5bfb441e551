"""Configuration of the monocular VO front end (docs/design.md sections 1 and 10: ORB-SLAM-style,
no loop closing, bounded map as the paper's modified ORB-SLAM). Units on every field."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VoConfig:
    """Every tunable of `uavpose.vo`. Pixel figures are at pyramid level 0 unless stated."""

    # --- features (ORB-SLAM: 1000-2000 features, 8 levels, factor 1.2, 30 px cells, FAST 20/7)
    n_features: int = 1000  # features kept per frame, spread over the grid [-]
    n_levels: int = 8  # image pyramid levels [-]
    scale_factor: float = 1.2  # pyramid scale step [-]
    grid_cell_px: int = 30  # cell of the spreading grid, at each level [px]
    fast_threshold: int = 10  # FAST threshold; the strongest corner of each cell is kept first [grey]
    edge_px: int = 19  # border without features (ORB patch 31 px) [px]

    # --- initialization (ORB-SLAM Initializer)
    init_min_features: int = 100  # a frame with fewer cannot start a map [-]
    init_min_matches: int = 100  # two-view matches needed [-]
    init_ratio: float = 0.8  # Lowe ratio of the two-view descriptor matching [-]
    init_max_disparity_px: float = 150.0  # a two-view match moving further is refused [px]
    init_rh_threshold: float = 0.45  # R_H = S_H/(S_H+S_F) above this -> homography [-]
    init_min_parallax_deg: float = 1.0  # median-ish parallax of the triangulated points [deg]
    init_prior_min_parallax_deg: float = 2.0  # the same, when only the gyro's hypothesis gives the motion [deg]
    init_min_triangulated: int = 50  # good points needed for the chosen motion [-]
    init_max_reference_age: int = 30  # frames before the reference frame is replaced [-]
    init_min_median_flow_px: float = 2.0  # below this the two views are "still", not tried [px]
    pixel_sigma: float = 1.0  # keypoint noise at level 0 [px]; level l has sigma * scale^l

    # --- tracking
    velocity_frames: int = 3  # the constant-velocity motion is averaged over this many frames [-]
    search_radius_px: float = 15.0  # projection search window (x level scale) [px]
    search_radius_wide_px: float = 40.0  # window when the narrow search finds too little [px]
    predict_level: bool = False  # search only keypoints near the predicted pyramid level (off: KITTI drifts more with it) [-]
    radius_by_level: bool = True  # search window x scale_factor^(point's level), as ORB-SLAM [-]
    max_hamming: int = 100  # descriptor distance accepted in projection search [bits]
    match_ratio: float = 0.9  # best/second-best distance ratio in projection search [-]
    min_tracked: int = 30  # inliers needed to call a frame tracked [-]
    pnp_reprojection_px: float = 4.0  # RANSAC threshold of the PnP fallback [px]
    pnp_iterations: int = 100  # RANSAC iterations of the PnP fallback [-]
    max_lost_frames: int = 3  # consecutive lost frames tried against the old map before a new one [-]
    max_frame_gap_s: float = 1.0  # a longer gap between frames ends the map: a new segment [s]

    # --- keyframes and mapping
    kf_track_ratio: float = 0.9  # new keyframe when tracked < ratio * reference keyframe's points [-]
    kf_min_frames: int = 0  # frames at least between keyframes [-]
    kf_max_frames: int = 20  # frames at most between keyframes [-]
    kf_min_tracked_for_new: int = 50  # also a keyframe when fewer points than this are tracked [-]
    triangulation_neighbours: int = 3  # previous keyframes searched for new points [-]
    triangulation_min_parallax_deg: float = 1.0  # new points need this parallax [deg]
    fuse_radius_px: float = 4.0  # window when projecting a new keyframe's points into its neighbours [px]
    fuse_max_hamming: int = 60  # descriptor distance accepted when fusing [bits]
    max_keyframes: int = 20  # bound on keyframes in the map; the oldest is dropped [-]
    max_map_points: int = 5000  # bound on map points; the least observed are dropped [-]
    cull_found_ratio: float = 0.25  # points found in < this fraction of predicted views are dropped [-]

    # --- local bundle adjustment
    ba_window: int = 6  # keyframes optimised by local BA (the older ones seen are fixed) [-]
    ba_solver: str = "schur"  # "schur" (LM, points eliminated) or "scipy" (least_squares, huber) [-]
    ba_iterations: int = 8  # LM iterations per local BA ("schur") [-]
    ba_max_nfev: int = 30  # function evaluations per local BA ("scipy") [-]
    ba_huber_px: float = 2.45  # Huber threshold, sqrt(5.991) pixel sigmas [px]
    ba_max_points: int = 0  # bound on the points of one local BA, the most observed kept (0: no bound) [-]
    ba_every_keyframes: int = 1  # run local BA every n-th keyframe (0: never) [-]
