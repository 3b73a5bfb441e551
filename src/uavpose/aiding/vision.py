"""The VO as an aiding source (docs/design.md sections 6-8): its segments (one map each, with its own
frame V and scale), the scale from the take-off's pairs of height changes, T_WV anchored at the
segment's first frame, and the visual pose update (white, or with the VO's error as states)."""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass

import numpy as np

from ..config import Config
from ..dataset import Calibration
from ..errors import InputError
from ..filter.eskf import Eskf, check_unit_quaternion
from ..filter.history import History
from ..geometry import quat_to_rot
from ..models.visual_pose import visual_pose_model, visual_pose_model_compiled, vo_to_world
from .counts import StreamCounts, fuse_or_refuse
from .scale import ScaleEstimator, ScalePair
from .scale_pairs import ScaleFrame, ScalePairs
from .time_offset import TimeOffset
from .vo_errors import VoErrorStates
from .vo_frame import R_WV_from_frame, VoAnchor

log = logging.getLogger(__name__)


def valid_vo_pose(p_VC: np.ndarray, q_VC: np.ndarray) -> bool:
    """A finite position and a unit quaternion (to 1e-3): anything else is dropped unread."""
    try:
        check_unit_quaternion(q_VC, "vo.q_VC", tol=1e-3)
    except InputError:
        return False
    return bool(np.isfinite(p_VC).all())


@dataclass(frozen=True)
class FirstFrame:
    """The segment's first VO pose, the frame that defines V (identity in ORB-SLAM's output),
    with the filter's pose then."""

    t_s: float
    R_WB: np.ndarray
    p_WB: np.ndarray
    p_VC: np.ndarray
    R_VC: np.ndarray


class VisionAiding:
    """The VO's segments, scale and frame, and its update."""

    def __init__(self, cfg: Config, calib: Calibration, fixed_vo_frame: tuple[float, np.ndarray] | None = None) -> None:
        self.cfg = cfg
        self.calib = calib
        self.fixed_vo_frame = fixed_vo_frame  # (lambda, T_WV) known by calibration (the paper, docs/design.md 7)
        # lambda and T_WV as filter states: from the segment's first frame (vision.scale_mode
        # "state"), or, with the VO's error as states, T_WV cloned there and lambda added at the
        # take-off's acceptance ("takeoff", the paper's phase; docs/design.md 6, 7)
        self.states_from_first = cfg.vision.scale_mode == "state" and fixed_vo_frame is None
        self.scale = self._scale_estimator()
        self.pairs = ScalePairs(cfg.scale)
        self.takeoff = ScaleEstimator(cfg.scale)  # scale_mode "state": the paper's take-off WLS, for VO alone
        self.takeoff_lambda: float | None = None  # its value once accepted (or settled)
        self.anchor: VoAnchor | None = None
        self.scale_value: float | None = None
        self.scale_sigma = float("nan")  # standard error of scale_value (NaN when fixed by calibration)
        self.scale_accepted_wide = False  # accepted once the climb was over, sigma above max_rel_sigma
        self.scale_log: History[tuple[float, float, float]] = History()  # (t, lambda, sigma) as applied
        self.fusing_since_s: float | None = None
        self.first: FirstFrame | None = None
        self.segment: int | None = None
        self.rejected_since_s: float | None = None  # first of the VO poses gated in a row
        self.rejected_r_p: list[np.ndarray] = []  # their position residuals in W [m]
        self.resets: list[float] = []  # times T_WV was anchored again after a long rejection
        self.fusion_anchor: VoAnchor | None = None  # the first anchor, as fusion began (the replay's)
        self.anchor_states = fixed_vo_frame is None and (cfg.vision.vo_error_model == "markov" or self.states_from_first)
        self.errors = VoErrorStates(cfg.vision, calib.T_BC, error_states=cfg.vision.vo_error_model == "markov")
        self.time_offset = TimeOffset(cfg.vision, calib.T_BC)  # t_d (docs/design.md 3.9)
        if fixed_vo_frame is not None:
            lam, T_WV = fixed_vo_frame
            self.scale_value = float(lam)
            self.anchor = VoAnchor(np.asarray(T_WV)[:3, :3], np.asarray(T_WV)[:3, 3], np.zeros(3), 0)

    def _scale_estimator(self) -> ScaleEstimator:
        """The WLS of the pairs; gated by ``scale.prior_min_dh_m`` when it gives lambda's prior only."""
        c = self.cfg.scale
        return ScaleEstimator(dataclasses.replace(c, min_dh_m=c.prior_min_dh_m) if self.states_from_first else c)

    # ------------------------------------------------------------ range heights for the scale

    def on_range(self, kf: Eskf, t_s: float, h_C: float | None) -> None:
        """A range reading's camera height (None: not valid) for the queued scale frames."""
        self.pairs.on_range(t_s, h_C, lambda: self.R_WV_estimate(kf), self.scale, self._on_pair)

    def _on_pair(self, pair: ScalePair, t_now: float) -> None:
        """Later vertical motion re-estimates lambda; T_WV moves with it (docs/design.md 6, 7). With
        lambda a state, the pair also goes to the paper's take-off WLS, which scales VO alone."""
        if self.states_from_first and self.takeoff_lambda is None:
            self.takeoff.add(pair.t0_s, pair.t1_s, pair.z, pair.h)
            if self.takeoff.accepted() or self.takeoff.settled(t_now):
                self.takeoff_lambda = self.takeoff.estimate()[0]
        if (self.cfg.scale.reestimate_in_flight and not self.anchor_states and pair.used
                and self.anchor is not None and self.scale.accepted()):
            self._apply_scale(t_now)

    # ------------------------------------------------------------ VO poses

    def fuse(self, kf: Eskf, t_s: float, p_VC: np.ndarray, q_VC: np.ndarray, segment: int, counts: StreamCounts) -> None:
        """A valid VO camera pose in V at the filter's time."""
        p_VC = np.asarray(p_VC, float)
        q_VC = np.asarray(q_VC, float)
        R_VC = quat_to_rot(q_VC / math.sqrt(q_VC @ q_VC))  # np.linalg.norm's arithmetic, without its overhead
        if self.segment is not None and segment != self.segment and self.fixed_vo_frame is None:
            self.new_segment(kf)
        self.segment = segment
        R_WB = quat_to_rot(kf.x.q_WB)
        if self.first is None:
            self.first = FirstFrame(t_s, R_WB, kf.x.p_WB.copy(), p_VC, R_VC)
            if self.anchor_states:
                self.errors.clone_anchor(kf, R_WB, R_VC)
        if self.states_from_first:
            position = self._scale_state(kf, t_s, p_VC, R_VC, R_WB, segment)
        elif not self._frame_known(kf, t_s, p_VC, R_VC, R_WB, segment):
            counts.unused += 1
            return
        else:
            position = True
        if self.fusing_since_s is None and position:
            self.fusing_since_s = t_s
        rec = self._update(kf, t_s, p_VC, R_VC, counts, position)
        if rec is None:
            return
        if rec.accepted:
            counts.used += 1
            self.rejected_since_s, self.rejected_r_p = None, []
            return
        counts.gated += 1
        if not position:  # an attitude alone says nothing of a jump of V's origin
            return
        if self.rejected_since_s is None:
            self.rejected_since_s = t_s
        self.rejected_r_p.append(np.asarray(rec.r[:3], float))
        reset_s = self.cfg.vision.vo_reset_after_s
        if reset_s > 0.0 and t_s - self.rejected_since_s >= reset_s:
            self.reanchor(kf, t_s, p_VC, R_VC)

    def reanchor(self, kf: Eskf, t_s: float, p_VC: np.ndarray, R_VC: np.ndarray) -> None:
        """Move V's origin in W by the mean position residual of the poses rejected in a row, and
        anchor V at this pose: after ``vision.vo_reset_after_s`` of rejection the VO's map is taken
        to have jumped (as PX4's EKF2 resets to external vision after a fusion timeout). Anchored
        here, a later change of the scale turns about this pose, not about one from before the
        jump. Only the translation: a rotation taken from one frame would carry that frame's
        attitude error into every later pose; the scale and the VO's error states are kept."""
        shift = -np.mean(self.rejected_r_p, axis=0)
        log.warning("VO rejected for %.2f s (since t = %.2f s): V moved by %.2f m in W at t = %.2f s",
                    t_s - self.rejected_since_s, self.rejected_since_s, float(np.linalg.norm(shift)), t_s)
        if self.anchor_states:
            self._reclone_origin(kf, p_VC, R_VC, shift)
        else:
            a = self.anchor
            p_WC, _ = vo_to_world(p_VC, R_VC, self.scale_value, a.T_WV(self.scale_value))
            self.anchor = VoAnchor(a.R_WV, p_WC + shift, p_VC, a.segment)
        self.pairs.frames.clear()
        self.rejected_since_s, self.rejected_r_p = None, []
        self.resets.append(t_s)

    def _reclone_origin(self, kf: Eskf, p_VC: np.ndarray, R_VC: np.ndarray, shift: np.ndarray) -> None:
        """The anchored model: V's origin ``p_WC0`` re-based at this pose and cloned again from
        the state that predicts it, ``p_WC0 = p^_WC + E e + t + psi + w`` (the visual pose's
        predicted position, docs/design.md 3.7), its noise the mean residual's."""
        R_WV, lam = kf.aug_x["theta_WV"], float(kf.aug_x["lambda"][0])
        value = kf.aug_x["p_WC0"] + lam * R_WV @ (p_VC - self.first.p_VC) + shift
        self.first = dataclasses.replace(self.first, p_VC=p_VC)
        _, H, R = self.errors.measurement(kf, p_VC, R_VC, p_VC)
        J = H[0:3].copy()
        for name in ("p_WC0", "theta_WV", "lambda"):  # what the measured side holds, at d = 0
            J[:, kf.aug_slice(name)] = 0.0
        kf.reclone_block("p_WC0", value, J, R[0:3, 0:3] / len(self.rejected_r_p))

    def _frame_known(self, kf: Eskf, t_s: float, p_VC: np.ndarray, R_VC: np.ndarray, R_WB: np.ndarray,
                     segment: int) -> bool:
        """Queue the frame for the scale pairs; False while the scale (and so T_WV) is unknown."""
        if self.anchor is None:
            self.pairs.frames.append(self._scale_frame(kf, t_s, p_VC, R_VC, R_WB))  # unbounded: the take-off
            if not self.scale.accepted():
                if not self.scale.settled(t_s):
                    return False
                self.scale_accepted_wide = True
            self._apply_scale(t_s)
            self._set_anchor(segment)
            self.pairs.frames.clear()
            if self.anchor_states:
                self.errors.add_scale(kf, self.scale_value, self.scale_sigma)
        elif self.calib.T_BR is not None and self.fixed_vo_frame is None:
            self.pairs.queue(self._scale_frame(kf, t_s, p_VC, R_VC, R_WB))
        return True

    def _set_anchor(self, segment: int) -> None:
        """T_WV anchored at the segment's first frame; the first of the run kept for the replay."""
        self.anchor = self.anchor_at_first(segment)
        if self.fusion_anchor is None:
            self.fusion_anchor = self.anchor

    def _scale_state(self, kf: Eskf, t_s: float, p_VC: np.ndarray, R_VC: np.ndarray, R_WB: np.ndarray,
                     segment: int) -> bool:
        """vision.scale_mode "state": queue the frame for the scale pairs; add lambda once its
        prior is known (:meth:`uavpose.aiding.scale.ScaleEstimator.prior`). True when lambda is a
        state (the whole pose is fused), False while only the VO's attitude is."""
        self.pairs.queue(self._scale_frame(kf, t_s, p_VC, R_VC, R_WB))
        if "lambda" in kf.aug_x:
            return True
        prior = self.scale.prior()
        if prior is None:
            return False
        self.scale_value, self.scale_sigma = prior
        self.scale_log.append((t_s, self.scale_value, self.scale_sigma))
        self.errors.add_scale(kf, self.scale_value, self.scale_sigma)
        self._set_anchor(segment)
        return True

    def _update(self, kf: Eskf, t_s: float, p_VC: np.ndarray, R_VC: np.ndarray, counts: StreamCounts,
                position: bool = True):
        rec = self._fuse_pose(kf, t_s, p_VC, R_VC, counts, position)
        self.time_offset.record(kf, t_s, rec)
        return rec

    def _fuse_pose(self, kf: Eskf, t_s: float, p_VC: np.ndarray, R_VC: np.ndarray, counts: StreamCounts,
                   position: bool = True):
        """The visual pose update, the one place its ``(r, H, R)`` is formed and fused, its prediction
        advanced by t_d (:mod:`uavpose.aiding.time_offset`); without ``position`` (lambda not yet a
        state) its attitude rows only, which need no scale."""
        self.time_offset.add(kf)
        shift = self.time_offset.shifted
        if self.anchor_states:
            r, H, R = shift(kf, self.errors.measurement(kf, p_VC, R_VC, self.first.p_VC))
            kind = "visual_pose"
            if not position:
                r, H, R, kind = r[3:6], H[3:6], R[3:6, 3:6], "visual_attitude"
            rec = fuse_or_refuse(kf, (r, H, R), kind, counts)
            if rec is not None and rec.accepted and "lambda" in kf.aug_x:
                lam = kf.aug_slice("lambda").start
                self.scale_value = float(kf.aug_x["lambda"][0])
                self.scale_sigma = float(np.sqrt(kf.P[lam, lam]))
                self.scale_log.append((t_s, self.scale_value, self.scale_sigma))
            return rec
        v = self.cfg.vision
        p_WC, R_WC = vo_to_world(p_VC, R_VC, self.scale_value, self.anchor.T_WV(self.scale_value))
        model = visual_pose_model if kf.reference_update else visual_pose_model_compiled
        return fuse_or_refuse(kf, shift(kf, model(kf.x, p_WC, R_WC, self.calib.T_BC, v.sigma_p_m, v.sigma_theta_rad)),
                              "visual_pose", counts)

    def _apply_scale(self, t_s: float) -> None:
        self.scale_value, self.scale_sigma = self.scale.estimate()
        self.scale_log.append((t_s, self.scale_value, self.scale_sigma))

    def _scale_frame(self, kf: Eskf, t_s: float, p_VC: np.ndarray, R_VC: np.ndarray, R_WB: np.ndarray) -> ScaleFrame:
        z = float(kf.x.p_WB[2] + (R_WB @ self.calib.T_BC[:3, 3])[2])
        return ScaleFrame(t_s, np.asarray(p_VC, float), R_VC, z_filter=z)

    def anchor_at_first(self, segment: int) -> VoAnchor:
        """``T_WV`` from the segment's first frame (docs/design.md 7 with k0 = the frame that defines V).

        Deviation from docs/design.md 7 (k0 = first pose after the scale is accepted): V is the camera
        frame of the map's first pose, so the filter's attitude there and ``R_BC`` give ``R_WV``
        with only that frame's VO error (zero for ORB-SLAM, whose first pose is the identity); a
        later frame would carry its whole VO attitude error (the paper's VO: 3-4 deg) into every
        fused pose. The lever arm and ``p_VC(k0)`` enter as docs/design.md 7 writes them.
        """
        f = self.first
        R_BC = self.calib.T_BC[:3, :3]
        return VoAnchor.at_frame(f.R_WB, f.p_WB, self.calib.T_BC, f.p_VC, R_WV_from_frame(f.R_WB, R_BC, f.R_VC), segment)

    # ------------------------------------------------------------ frames and segments

    def R_WV_estimate(self, kf: Eskf) -> np.ndarray | None:
        """``R_WV`` as the scale pairs use it: the filter's state, else from the first frame of the segment."""
        if self.anchor_states and "theta_WV" in kf.aug_x:
            return kf.aug_x["theta_WV"]
        if self.anchor is not None:
            return self.anchor.R_WV
        if self.first is None:
            return None
        return R_WV_from_frame(self.first.R_WB, self.calib.T_BC[:3, :3], self.first.R_VC)

    def vo_alone_frame(self) -> tuple[float, np.ndarray] | None:
        """``(lambda, T_WV)`` for VO alone, a scale that owes nothing to the filter: with lambda a
        state from the first frame (``scale_mode`` state), the paper's take-off WLS once it would
        have been accepted (lambda's early prior is only 3 pairs), else the WLS of the pairs so far;
        in the take-off mode, the take-off's value as first applied when the filter refines it
        (anchor states), else the one in use."""
        if self.anchor is None or self.scale_value is None:
            return None
        lam = self.scale_value
        if self.states_from_first:
            lam = self.takeoff_lambda if self.takeoff_lambda is not None else (
                float(self.scale.estimate()[0]) if self.scale.n_used > 0 else self.scale_value)
        elif self.anchor_states and self.scale_log:
            lam = self.scale_log[0][1]
        return lam, self.anchor.T_WV(lam)

    def new_segment(self, kf: Eskf) -> None:
        """A new VO map: its own frame and scale; collect pairs again (docs/design.md section 7)."""
        self.rejected_since_s, self.rejected_r_p = None, []
        self.anchor = None
        self.first = None
        if self.anchor_states:
            kf.drop_augmented()
        self.scale = self._scale_estimator()
        self.takeoff, self.takeoff_lambda = ScaleEstimator(self.cfg.scale), None
        self.pairs.frames.clear()
