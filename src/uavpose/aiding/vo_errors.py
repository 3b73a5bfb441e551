"""The VO's error as filter states (vision.vo_error_model "markov", docs/design.md 3.4 and 7): T_WV
cloned at V's first frame, the scale, the slow position error, the along-track error, the
attitude drift, the scale drift of the increments and the position random walk."""

from __future__ import annotations

import numpy as np

from ..config import VisionConfig
from ..filter.augmented import Constant, GaussMarkov, PathScaleDrift, RandomWalk
from ..filter.eskf import Eskf, Idx
from ..geometry import quat_to_rot, skew
from ..models.visual_pose_anchored import (
    AlongTrack,
    AnchoredPoseOptions,
    anchored_visual_pose_model,
    anchored_visual_pose_model_compiled,
)
from .vo_frame import R_WV_from_frame


# The variance a VO error block starts with at V's first frame: zero in effect (1 um, 1 urad),
# positive so that the updates at that frame (the poses queued from the static window enter at
# one time, before any propagation) leave a valid covariance.
START_VAR = 1e-12


def _start(k: int) -> np.ndarray:
    return START_VAR * np.eye(k)


def horizontal_travel(v_WB: np.ndarray) -> tuple[np.ndarray, float] | None:
    """The horizontal direction of travel u in W (3,) and the speed [m/s]; None while still."""
    v_h = np.array([v_WB[0], v_WB[1], 0.0])
    speed = float(np.linalg.norm(v_h))
    return None if speed <= 1e-6 else (v_h / speed, speed)


class VoErrorStates:
    """Adds the VO's error states to the filter, keeps their noise frames, and forms the anchored
    visual pose measurement from them."""

    def __init__(self, cfg: VisionConfig, T_BC: np.ndarray, error_states: bool = True) -> None:
        self.cfg = cfg
        self.T_BC = T_BC
        self.error_states = error_states  # False: the white model, T_WV and lambda its only states
        if error_states:
            self.opts = AnchoredPoseOptions(
                slow_in_map=cfg.vo_slow_frame == "map", track_state=cfg.vo_track_length_m > 0.0,
                white_p_C_m=cfg.vo_white_p_C_m, white_theta_C_rad=cfg.vo_white_theta_C_rad,
                track_white_m=cfg.vo_track_white_m, track_ref_speed_m_s=cfg.vo_track_ref_speed_m_s)
        else:  # docs/design.md 3.4's noise, isotropic (so the same in C as in W); no along-track term
            self.opts = AnchoredPoseOptions(
                slow_in_map=False, track_state=False, white_p_C_m=(cfg.sigma_p_m,) * 3,
                white_theta_C_rad=(cfg.sigma_theta_rad,) * 3, track_white_m=0.0,
                track_ref_speed_m_s=cfg.vo_track_ref_speed_m_s)

    def clone_anchor(self, kf: Eskf, R_WB: np.ndarray, R_VC: np.ndarray) -> None:
        """Put ``R_WV`` and the camera position at V's first frame into the filter as clones of
        the current attitude and position errors: ``dtheta_WV = R_VC R_BC^T dtheta``,
        ``dp_WC0 = dp - R_WB [p_BC x] dtheta``; then the VO's error states."""
        R_BC, p_BC = self.T_BC[:3, :3], self.T_BC[:3, 3]
        n = kf.P.shape[0]
        J = np.zeros((3, n))
        J[:, Idx.theta] = R_VC @ R_BC.T
        kf.add_block("theta_WV", "rot", R_WV_from_frame(R_WB, R_BC, R_VC), J, np.zeros((3, 3)), Constant())
        J = np.zeros((3, n + 3))
        J[:, Idx.p] = np.eye(3)
        J[:, Idx.theta] = -R_WB @ skew(p_BC)
        kf.add_block("p_WC0", "vec", kf.x.p_WB + R_WB @ p_BC, J, np.zeros((3, 3)), Constant())
        if self.error_states:
            self._add_error_states(kf)
        elif self.cfg.vo_pos_drift_m_sqrt_s > 0.0:  # the white model: a VO's drift only, so lambda does not take it
            kf.add_block("vo_drift_W", "vec", np.zeros(3), np.zeros((3, kf.P.shape[0])), _start(3),
                         RandomWalk(self.cfg.vo_pos_drift_m_sqrt_s**2))

    def _add_error_states(self, kf: Eskf) -> None:
        """The VO's error states, all zero at V's first frame, where they start (not at the
        scale's acceptance: by then the VO's drift has grown for the whole climb, and states added
        then with zero covariance pull it into the yaw and the gyro's z bias): the slow position
        error (Gauss-Markov in distance, in C or V), the along-track error (Gauss-Markov in
        horizontal distance, when it is a state), the attitude drift in C (random walk), the
        scale drift of the increments and the error it has built up (path-scale block
        ``[psi, l]``) and the position random walk in W."""
        v = self.cfg
        k = 3 * v.vo_slow_order
        kf.add_block("vo_slow", "vec", np.zeros(k), np.zeros((k, kf.P.shape[0])), _start(k),
                     GaussMarkov(np.asarray(v.vo_slow_sigma_C_m), v.vo_slow_length_m, order=v.vo_slow_order,
                                 per="distance"))
        if self.opts.slow_in_map:
            self._set_slow_error_frame(kf)
        if self.opts.track_state:
            k = 2 * v.vo_track_order  # horizontal: x and y of W
            kf.add_block("vo_track", "vec", np.zeros(k), np.zeros((k, kf.P.shape[0])), _start(k),
                         GaussMarkov(np.full(2, v.vo_track_white_m), v.vo_track_length_m, order=v.vo_track_order,
                                     per="horizontal_distance"))
            self._set_track_error_frame(kf)
        kf.add_block("vo_drift_C", "vec", np.zeros(3), np.zeros((3, kf.P.shape[0])), _start(3),
                     RandomWalk(np.asarray(v.vo_att_drift_C_rad_sqrt_s) ** 2))
        kf.add_block("vo_scale_path", "vec", np.zeros(4), np.zeros((4, kf.P.shape[0])), _start(4),
                     PathScaleDrift(v.scale_rw_sqrt_s**2))
        kf.add_block("vo_drift_W", "vec", np.zeros(3), np.zeros((3, kf.P.shape[0])), _start(3),
                     RandomWalk(v.vo_pos_drift_m_sqrt_s**2))

    @staticmethod
    def add_scale(kf: Eskf, scale: float, sigma: float) -> None:
        """lambda, with its prior's sigma (the take-off's accepted WLS, or the first pairs' prior
        with vision.scale_mode "state"), independent of the rest."""
        kf.add_block("lambda", "vec", [scale], np.zeros((1, kf.P.shape[0])), [[sigma**2]], Constant())

    def update_noise_frames(self, kf: Eskf) -> None:
        """Before a stretch of IMU prediction: the noise frames of the blocks that follow the
        camera (slow error in the map) or the direction of travel (along-track error)."""
        if "vo_slow" not in kf.aug_x:
            return
        if self.opts.slow_in_map:
            self._set_slow_error_frame(kf)
        if self.opts.track_state:
            self._set_track_error_frame(kf)

    def _set_slow_error_frame(self, kf: Eskf) -> None:
        """The slow error in the map builds up in V along the camera's axes of the moment: its
        noise frame is the filter's ``R_VC = R_WV^T R_WB R_BC``."""
        R_VC = kf.aug_x["theta_WV"].T @ quat_to_rot(kf.x.q_WB) @ self.T_BC[:3, :3]
        kf.set_markov_frame("vo_slow", R_VC)

    def _set_track_error_frame(self, kf: Eskf) -> None:
        """The along-track error, in W as the VO's map shows it (seen through R_WV, whose error
        reaches it through the R_WV columns of the visual pose's H), builds up along the
        horizontal direction of travel u, plus its expected spread across the track from the
        velocity's error, ``E[u u^T] = u u^T + var(a_v) c c^T`` with ``a_v = c.dv/|v|``: the noise
        frame ``[u, sqrt(var a_v) c]`` in W's x-y. No direction, no noise."""
        travel = horizontal_travel(kf.x.v_WB)
        if travel is None:
            kf.set_markov_frame("vo_track", np.zeros((2, 2)))
            return
        u, speed = travel[0][:2], travel[1]
        c = np.array([-u[1], u[0]])
        vx = Idx.v.start
        spread = np.sqrt(max(float(c @ kf.P[vx:vx + 2, vx:vx + 2] @ c), 0.0)) / speed  # of v_x, v_y
        kf.set_markov_frame("vo_track", np.column_stack([u, spread * c]))

    def along_track(self, kf: Eskf) -> AlongTrack | None:
        """The white along-track error as the filter sees it: the horizontal direction of travel
        u, the speed, and the variance ``j P j`` of the angle across the track ``a = j dx``
        between u and the direction the error really lies along (the TRUE direction of travel,
        seen through R_WV): ``a = c.dv/|v| - (R_WV dtheta_WV)_z``. None while hovering.

        That variance adds across the track, where the VO's error is millimetres: without it a
        degree of heading in a turn is a many-sigma residual and the VO is gated out. The angle
        times the along-track error is a product of two Gaussians: the innovation has the right
        variance but heavier tails than a Gaussian (tests/app/test_demo.py shows it)."""
        travel = horizontal_travel(kf.x.v_WB)
        if travel is None:
            return None
        u, speed = travel
        j = self.along_track_row(kf, u, speed)
        return AlongTrack(u, speed, float(j @ kf.P @ j))

    @staticmethod
    def along_track_row(kf: Eskf, u: np.ndarray, speed: float) -> np.ndarray:
        """The row j of the angle across the track, ``a = j dx``."""
        j = np.zeros(kf.P.shape[0])
        j[Idx.v] = np.array([-u[1], u[0], 0.0]) / speed
        j[kf.aug_slice("theta_WV")] = -kf.aug_x["theta_WV"][2]
        return j

    def measurement(self, kf: Eskf, p_VC: np.ndarray, R_VC: np.ndarray,
                    p_VC0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(r, H, R) of the anchored visual pose (:mod:`uavpose.models.visual_pose_anchored`), by
        its compiled form (the readable one with the filter's ``reference_update``)."""
        track = None if self.opts.track_state or not self.error_states else self.along_track(kf)
        model = anchored_visual_pose_model if kf.reference_update else anchored_visual_pose_model_compiled
        return model(kf.x, kf.aug_x, kf.aug_slice, kf.P.shape[0], p_VC, R_VC, p_VC0, self.T_BC, self.opts, track)
