"""The streaming estimator after alignment (DESIGN.md section 8): push measurements in time
order, read the state. It owns the ESKF, the scale pairs and T_WV; :mod:`uavpose.pipeline` runs a
whole dataset through it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .align import AlignmentResult
from .config import Config
from .dataset import Calibration
from .errors import ConfigError, InputError
from .filter.eskf import Eskf, Idx, check_unit_quaternion
from .aiding.vo_frame import R_WV_from_frame, VoAnchor
from .geometry import quat_to_rot, right_jacobian, skew, so3_exp, so3_log
from .models.mag import mag_heading_model
from .models.range_height import range_height_model, tilt_cosine
from .models.visual_pose import visual_pose_model, vo_to_world
from .aiding.scale import ScaleEstimator


@dataclass
class StreamCounts:
    """Per-stream bookkeeping (summary.json): read = used + gated + unused + late + dropped."""

    read: int = 0
    used: int = 0
    gated: int = 0
    unused: int = 0  # arrived in a phase that does not fuse it (before scale, no T_WV, out of reach)
    late: int = 0
    dropped: int = 0  # malformed, refused before it reached the filter


@dataclass
class _ScaleFrame:
    t_s: float
    p_VC: np.ndarray
    R_VC: np.ndarray
    z_filter: float = 0.0  # camera height in W from the range-aided filter at t_s [m]
    h_C: float | None = None  # camera height used for the pair [m]; None until known valid


@dataclass
class Estimator:
    """Streaming estimator after alignment (DESIGN.md section 8). Push measurements in time order."""

    cfg: Config
    calib: Calibration
    alignment: AlignmentResult
    ground_z_m: float = 0.0
    use_range_height: bool = True
    use_mag_heading: bool = False
    counts: dict[str, StreamCounts] = field(default_factory=dict)
    scale: ScaleEstimator | None = None
    anchor: VoAnchor | None = None
    scale_value: float | None = None
    scale_sigma: float = float("nan")  # standard error of scale_value (NaN when fixed by calibration)
    scale_accepted_wide: bool = False  # accepted once the climb was over, sigma above max_rel_sigma (ScaleConfig.accept_after_s)
    scale_log: list[tuple[float, float, float]] = field(default_factory=list)  # (t, lambda, sigma) as applied
    fusing_since_s: float | None = None
    _frames: list[_ScaleFrame] = field(default_factory=list)
    _first: tuple | None = None  # (t, R_WB, p_WB, p_VC, R_VC) of the segment's first frame
    _last_range: tuple[float, float | None] | None = None
    _last_raw: tuple[float, float] | None = None  # (t, range) of the last valid reading, used or not
    _segment: int | None = None
    fixed_vo_frame: tuple[float, np.ndarray] | None = None  # (lambda, T_WV) known by calibration

    def __post_init__(self) -> None:
        self.kf: Eskf = self.alignment.filter
        if self.cfg.vision.vo_error_model not in ("white", "markov"):
            raise ConfigError(f"vision.vo_error_model: expected 'white' or 'markov', got {self.cfg.vision.vo_error_model!r}")
        if self.cfg.vision.vo_slow_frame not in ("camera", "map"):
            raise ConfigError(f"vision.vo_slow_frame: expected 'camera' or 'map', got {self.cfg.vision.vo_slow_frame!r}")
        if not self.cfg.vision.vo_track_length_m >= 0.0:
            raise ConfigError(f"vision.vo_track_length_m: expected >= 0 (0: white), got {self.cfg.vision.vo_track_length_m!r}")
        if self.cfg.vision.vo_track_order not in (1, 2):
            raise ConfigError(f"vision.vo_track_order: expected 1 or 2, got {self.cfg.vision.vo_track_order!r}")
        self.scale = ScaleEstimator(self.cfg.scale)
        if self.fixed_vo_frame is not None:  # the paper fixes them by calibration (DESIGN.md 7)
            lam, T_WV = self.fixed_vo_frame
            self.scale_value = float(lam)
            self.anchor = VoAnchor(np.asarray(T_WV)[:3, :3], np.asarray(T_WV)[:3, 3], np.zeros(3), 0)
        for s in ("imu", "range", "vo", "mag"):
            self.counts[s] = StreamCounts()

    # ------------------------------------------------------------ IMU

    def push_imu_batch(self, t_s: np.ndarray, gyro: np.ndarray, acc: np.ndarray) -> dict[str, np.ndarray]:
        """Propagate through IMU samples (validated stream); returns per-sample outputs."""
        n = len(t_s)
        self.counts["imu"].read += n
        if self._anchor_states and "vo_slow" in self.kf.aug_x:
            if self._slow_in_map:
                self._set_slow_error_frame()
            if self._track_markov:
                self._set_track_error_frame()
        out = self.kf.predict_batch(t_s, gyro, acc)
        self.counts["imu"].used += n
        return out

    def _late(self, stream: str, t_s: float) -> bool:
        if t_s < self.kf.t_s - 1e-12:
            self.counts[stream].late += 1
            return True
        return False

    # ------------------------------------------------------------ range

    def push_range(self, t_s: float, range_m: float) -> None:
        """A range reading at the filter's current time (the caller propagated to ``t_s``)."""
        c = self.counts["range"]
        c.read += 1
        if self._late("range", t_s):
            return
        R_WB = quat_to_rot(self.kf.x.q_WB)
        T_BR = self.calib.T_BR
        valid = (
            T_BR is not None
            and np.isfinite(range_m)
            and self.calib.range_min_m <= range_m <= self.calib.range_max_m
            and tilt_cosine(R_WB, T_BR) >= np.cos(self.cfg.scale.max_tilt_rad)
        )
        prev, self._last_raw = self._last_raw, ((t_s, float(range_m)) if valid else None)
        if not valid:
            c.unused += 1
            self._resolve_frames(t_s, None)
            self._last_range = (t_s, None)
            return
        tol = self.cfg.vision.range_consistency_m
        if tol > 0.0 and not self._consistent(prev, t_s, float(range_m), tol):
            c.gated += 1
            self._resolve_frames(t_s, None)
            self._last_range = (t_s, None)
            return
        if self.use_range_height:
            rec = self.kf.update(*range_height_model(self.kf.x, range_m, T_BR, self.ground_z_m, self.cfg.vision.range_sigma_m), kind="range_height")
            accepted = rec.accepted
        else:
            accepted = True
        c.used += accepted
        c.gated += not accepted
        h_C = None
        if accepted:  # a gated reading (spurious echo) gives no scale height either
            R_WB = quat_to_rot(self.kf.x.q_WB)
            h_C = range_m * tilt_cosine(R_WB, T_BR) + float((R_WB @ (self.calib.T_BC[:3, 3] - T_BR[:3, 3]))[2])
        self._resolve_frames(t_s, h_C)
        self._last_range = (t_s, h_C)

    def _consistent(self, prev: tuple[float, float] | None, t_s: float, range_m: float, tol_m: float) -> bool:
        """The reading agrees with the previous valid one, no more than 0.2 s before it."""
        if prev is None or t_s - prev[0] > 0.2:
            return False
        return abs(range_m - prev[1]) <= tol_m + abs(float(self.kf.x.v_WB[2])) * (t_s - prev[0])

    def _resolve_frames(self, t_s: float, h_C: float | None) -> None:
        """Give the queued scale frames their range height, interpolated between two valid readings."""
        if not self._frames or self._last_range is None:
            return
        t_prev, h_prev = self._last_range
        for fr in self._frames:
            if fr.h_C is None and t_prev <= fr.t_s <= t_s and h_prev is not None and h_C is not None:
                if self.cfg.scale.height_source == "filter":
                    fr.h_C = fr.z_filter
                else:
                    a = (fr.t_s - t_prev) / (t_s - t_prev) if t_s > t_prev else 0.0
                    fr.h_C = (1 - a) * h_prev + a * h_C
        self._make_pairs(t_s)

    def _make_pairs(self, t_now: float) -> None:
        """Pairs ``pair_dt_s`` apart with heights at both ends (DESIGN.md section 6). Each end is
        the mean of ``end_frames`` consecutive frames (VO position and height), which divides
        the VO's frame-to-frame jitter by sqrt(end_frames) without changing the baseline."""
        frames = self._frames
        k = max(1, self.cfg.scale.end_frames)
        stale = t_now - 0.2
        while len(frames) >= 2:
            if any(f.h_C is None for f in frames[:k]):
                if any(f.h_C is None and f.t_s < stale for f in frames[:k]):
                    frames.pop(0)  # never got a valid height (dropout, spurious echo, out of reach)
                    continue
                return
            j = next((i for i, f in enumerate(frames) if f.t_s - frames[0].t_s >= self.cfg.scale.pair_dt_s - 1e-6), None)
            if j is None or len(frames) < j + k:
                return
            end = frames[j:j + k]
            if any(f.h_C is None for f in end):
                if any(f.h_C is None and f.t_s < stale for f in end):
                    frames.pop(0)
                    continue
                return
            start = frames[:k]
            dp = np.mean([f.p_VC for f in end], axis=0) - np.mean([f.p_VC for f in start], axis=0)
            dh = float(np.mean([f.h_C for f in end]) - np.mean([f.h_C for f in start]))
            z = float((self.R_WV_estimate() @ dp)[2])
            pair = self.scale.add(start[0].t_s, end[0].t_s, z, dh)
            if self.cfg.scale.reestimate_in_flight and not self._anchor_states and pair.used and self.anchor is not None and self.scale.accepted():
                # later vertical motion re-estimates lambda; T_WV moves with it (DESIGN.md 6, 7)
                self._apply_scale(t_now)
            del frames[:j]

    # ------------------------------------------------------------ VO

    def push_vo(self, t_s: float, p_VC: np.ndarray, q_VC: np.ndarray, segment: int = 0) -> None:
        """A VO camera pose in V at the filter's current time."""
        c = self.counts["vo"]
        c.read += 1
        try:
            check_unit_quaternion(q_VC, "vo.q_VC", tol=1e-3)
            if not np.isfinite(p_VC).all():
                raise InputError("vo.p_VC: non-finite value")
        except InputError:
            c.dropped += 1
            return
        if self._late("vo", t_s):
            return
        R_VC = quat_to_rot(np.asarray(q_VC) / np.linalg.norm(q_VC))
        if self._segment is not None and segment != self._segment and self.fixed_vo_frame is None:
            self._new_segment()
        self._segment = segment
        x = self.kf.x
        R_WB = quat_to_rot(x.q_WB)
        if self._first is None:  # the frame that defines V (identity in ORB-SLAM's output)
            self._first = (t_s, R_WB, x.p_WB.copy(), np.asarray(p_VC, float), R_VC)
            if self._anchor_states:
                self._clone_anchor(R_WB, R_VC)
        if self.anchor is None:
            self._frames.append(self._scale_frame(t_s, p_VC, R_VC, R_WB))
            if not self.scale.accepted():
                if not self.scale.settled(t_s):
                    c.unused += 1
                    return
                self.scale_accepted_wide = True
            self._apply_scale(t_s)
            self.anchor = self._anchor_at_first(segment)
            self._frames.clear()
            if self._anchor_states:
                self._add_scale_state()
        elif self.calib.T_BR is not None and self.fixed_vo_frame is None:
            self._frames.append(self._scale_frame(t_s, p_VC, R_VC, R_WB))
            if len(self._frames) > 4 * self.cfg.scale.pair_dt_s * 100:  # no range readings: bounded
                del self._frames[0]
        if self.fusing_since_s is None:
            self.fusing_since_s = t_s
        v = self.cfg.vision
        if self._anchor_states:
            rec = self.kf.update(*self._visual_pose_with_anchor(np.asarray(p_VC, float), R_VC), kind="visual_pose")
            if rec.accepted:
                lam = self.kf.aug_slice("lambda").start
                self.scale_value = float(self.kf.aug_x["lambda"][0])
                self.scale_sigma = float(np.sqrt(self.kf.P[lam, lam]))
                self.scale_log.append((t_s, self.scale_value, self.scale_sigma))
        else:
            p_WC, R_WC = vo_to_world(np.asarray(p_VC, float), R_VC, self.scale_value, self.anchor.T_WV(self.scale_value))
            rec = self.kf.update(*visual_pose_model(x, p_WC, R_WC, self.calib.T_BC, v.sigma_p_m, v.sigma_theta_rad), kind="visual_pose")
        if rec.accepted:
            c.used += 1
        else:
            c.gated += 1

    @property
    def _anchor_states(self) -> bool:
        return self.cfg.vision.vo_error_model == "markov" and self.fixed_vo_frame is None

    def _clone_anchor(self, R_WB: np.ndarray, R_VC: np.ndarray) -> None:
        """Put ``R_WV`` and the camera position at V's first frame into the filter as clones of
        the current attitude and position errors: ``dtheta_WV = R_VC R_BC^T dtheta``,
        ``dp_WC0 = dp - R_WB [p_BC x] dtheta``."""
        R_BC, p_BC = self.calib.T_BC[:3, :3], self.calib.T_BC[:3, 3]
        n = self.kf.P.shape[0]
        J = np.zeros((3, n))
        J[:, Idx.theta] = R_VC @ R_BC.T
        self.kf.augment("theta_WV", "rot", R_WV_from_frame(R_WB, R_BC, R_VC), J, np.zeros((3, 3)))
        J = np.zeros((3, n + 3))
        J[:, Idx.p] = np.eye(3)
        J[:, Idx.theta] = -R_WB @ skew(p_BC)
        self.kf.augment("p_WC0", "vec", self.kf.x.p_WB + R_WB @ p_BC, J, np.zeros((3, 3)))
        self._add_vo_error_states()

    def _add_vo_error_states(self) -> None:
        """The VO's error states, all zero at V's first frame, where they start (not at the
        scale's acceptance: by then the emulator's drift has grown for the whole climb, 0.26 deg
        per axis after its 4.5 s, and states added then with zero covariance pulled it into the
        yaw and the gyro's z bias, b_gz error 40 -> 100 deg/h within 1 s of fusing, seeds 0-9):
        the slow position error (Gauss-Markov in distance, in C or V by ``vo_slow_frame``), the
        attitude drift in C (random walk), the scale drift of the increments and the error it
        has built up (path-scale block ``[psi, l]``) and the position random walk in W."""
        v, kf = self.cfg.vision, self.kf
        k = 3 * v.vo_slow_order
        kf.augment("vo_slow", "vec", np.zeros(k), np.zeros((k, kf.P.shape[0])), np.zeros((k, k)),
                   markov=(np.asarray(v.vo_slow_sigma_C_m), v.vo_slow_length_m), markov_order=v.vo_slow_order)
        if self._slow_in_map:
            self._set_slow_error_frame()
        if self._track_markov:
            k = 2 * v.vo_track_order  # horizontal: x and y of W
            kf.augment("vo_track", "vec", np.zeros(k), np.zeros((k, kf.P.shape[0])), np.zeros((k, k)),
                       markov=(np.full(2, v.vo_track_white_m), v.vo_track_length_m), markov_order=v.vo_track_order,
                       markov_horizontal=True)
            self._set_track_error_frame()
        kf.augment("vo_drift_C", "vec", np.zeros(3), np.zeros((3, kf.P.shape[0])), np.zeros((3, 3)),
                   np.asarray(v.vo_att_drift_C_rad_sqrt_s) ** 2)
        kf.augment("vo_scale_path", "vec", np.zeros(4), np.zeros((4, kf.P.shape[0])), np.zeros((4, 4)),
                   v.scale_rw_sqrt_s**2, path_scale=True)
        kf.augment("vo_drift_W", "vec", np.zeros(3), np.zeros((3, kf.P.shape[0])), np.zeros((3, 3)),
                   v.vo_pos_drift_m_sqrt_s**2)

    @property
    def _slow_in_map(self) -> bool:
        return self.cfg.vision.vo_slow_frame == "map"

    def _set_slow_error_frame(self) -> None:
        """vo_slow_frame "map": the slow error builds up in V along the camera's axes of the
        moment: its noise frame is the filter's ``R_VC = R_WV^T R_WB R_BC``."""
        R_VC = self.kf.aug_x["theta_WV"].T @ quat_to_rot(self.kf.x.q_WB) @ self.calib.T_BC[:3, :3]
        self.kf.set_markov_frame("vo_slow", R_VC)

    @property
    def _track_markov(self) -> bool:
        return self.cfg.vision.vo_track_length_m > 0.0

    def _set_track_error_frame(self) -> None:
        """vo_track_length_m > 0: the along-track error, in W as the VO's map shows it (seen
        through R_WV, whose error reaches it through the R_WV columns of the visual pose's H),
        builds up along the horizontal direction of travel u, plus its expected spread across the
        track from the velocity's error, ``E[u u^T] = u u^T + var(a_v) c c^T`` with
        ``a_v = c.dv/|v|``: the noise frame ``[u, sqrt(var a_v) c]`` in W's x-y. No direction, no noise."""
        kf = self.kf
        travel = self._horizontal_travel()
        if travel is None:
            kf.set_markov_frame("vo_track", np.zeros((2, 2)))
            return
        u, speed = travel[0][:2], travel[1]
        c = np.array([-u[1], u[0]])
        vx = Idx.v.start
        spread = np.sqrt(max(float(c @ kf.P[vx:vx + 2, vx:vx + 2] @ c), 0.0)) / speed  # of v_x, v_y
        kf.set_markov_frame("vo_track", np.column_stack([u, spread * c]))

    def _add_scale_state(self) -> None:
        """Once the take-off's scale is accepted: lambda, with its WLS sigma, independent of the rest."""
        kf = self.kf
        kf.augment("lambda", "vec", [self.scale_value], np.zeros((1, kf.P.shape[0])), [[self.scale_sigma**2]])

    def _visual_pose_with_anchor(self, p_VC: np.ndarray, R_VC: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The visual pose with the VO's error modelled (vision.vo_error_model "markov").

        Measured (from the VO): ``p~ = p_WC0 + lambda R_WV (p_VC - p_VC0)``, ``R~ = R_WV R_VC``.
        Predicted: ``p_WC + E e + t + psi + w`` and ``R_WC Exp(a_C)``: the slow position error ``e``
        (``E = R_WC``, in C, or ``R_WV``, in V by ``vo_slow_frame``), the along-track error ``t``
        (W's x-y, when ``vo_track_length_m`` > 0), the scale drift's error ``psi``, the position
        random walk ``w`` and the attitude drift ``a_C``. H columns beyond
        the core block: ``lambda R_WV [d x]`` (R_WV; ``d - e/lambda`` when e is in V), ``-I``
        (p_WC0), ``-R_WV d`` (lambda), ``E`` (e), ``I`` (t, psi, w) on the position rows;
        ``-R_VC^T`` (R_WV) and ``J_r(a_C)`` (a_C) on the attitude rows. White part: in C
        ``vo_white_*``, plus, when the along-track error is white (``vo_track_length_m`` 0), that
        error along the horizontal velocity and its leak across the track (:meth:`_along_track_direction`)."""
        kf, v = self.kf, self.cfg.vision
        R_WV, p0, lam = kf.aug_x["theta_WV"], kf.aug_x["p_WC0"], float(kf.aug_x["lambda"][0])
        e, a_C = kf.aug_x["vo_slow"][:3], kf.aug_x["vo_drift_C"]
        t_W = np.r_[kf.aug_x["vo_track"][:2], 0.0] if self._track_markov else np.zeros(3)  # along-track error, in W
        R_WB = quat_to_rot(kf.x.q_WB)
        R_BC, p_BC = self.calib.T_BC[:3, :3], self.calib.T_BC[:3, 3]
        R_WC = R_WB @ R_BC
        E = R_WV if self._slow_in_map else R_WC  # the slow error's frame: V (map) or C (camera)
        p_WC = kf.x.p_WB + R_WB @ p_BC
        d = p_VC - self._first[3]
        p_meas = p0 + lam * R_WV @ d
        R_meas = R_WV @ R_VC
        psi = kf.aug_x["vo_scale_path"][:3] + kf.aug_x["vo_drift_W"]
        p_pred = p_WC + E @ e + t_W + psi
        R_pred = R_WC @ so3_exp(a_C)
        r = np.concatenate([p_meas - p_pred, so3_log(R_pred.T @ R_meas)])
        n = kf.P.shape[0]
        H = np.zeros((6, n))
        H[0:3, Idx.p] = np.eye(3)
        H[0:3, Idx.theta] = -R_WB @ skew(p_BC if self._slow_in_map else p_BC + R_BC @ e)
        H[3:6, Idx.theta] = so3_exp(a_C).T @ R_BC.T
        th, pw, sl = kf.aug_slice("theta_WV"), kf.aug_slice("p_WC0"), kf.aug_slice("lambda")
        # The scale and R_WV columns at the PREDICTED displacement, not the measured one: the
        # VO's along-track noise lies along d, and a Jacobian built from it correlates with the
        # residual and walks lambda down (errors in variables; measured: -4 % over the flight).
        d_hat = R_WV.T @ (p_pred - p0) / lam
        H[0:3, th] = lam * R_WV @ skew(d_hat - (e / lam if self._slow_in_map else 0.0))
        H[0:3, pw] = -np.eye(3)
        H[0:3, sl] = -(R_WV @ d_hat)[:, None]
        e_sl = kf.aug_slice("vo_slow")
        H[0:3, e_sl.start:e_sl.start + 3] = E  # its derivative (order 2) is not seen
        if self._track_markov:
            t_sl = kf.aug_slice("vo_track")
            H[0:2, t_sl.start:t_sl.start + 2] = np.eye(2)
        H[0:3, kf.aug_slice("vo_scale_path").start + np.arange(3)] = np.eye(3)
        H[0:3, kf.aug_slice("vo_drift_W")] = np.eye(3)
        H[3:6, th] = -R_VC.T
        H[3:6, kf.aug_slice("vo_drift_C")] = right_jacobian(a_C)
        R_p = R_WC @ np.diag(np.square(v.vo_white_p_C_m)) @ R_WC.T
        track = None if self._track_markov else self._along_track_direction()
        if track is not None:
            u, speed, j = track
            c = np.array([-u[1], u[0], 0.0])
            var_a = float(j @ kf.P @ j)
            g2 = (v.vo_track_white_m * min(1.0, speed / v.vo_track_ref_speed_m_s)) ** 2
            R_p = R_p + g2 * (np.outer(u, u) + var_a * np.outer(c, c))
        R = np.zeros((6, 6))
        R[0:3, 0:3] = R_p
        R[3:6, 3:6] = np.diag(np.square(v.vo_white_theta_C_rad))
        return r, H, R

    def _horizontal_travel(self) -> tuple[np.ndarray, float] | None:
        """The filter's horizontal direction of travel u in W (3,) and speed; None while still."""
        v_h = np.array([self.kf.x.v_WB[0], self.kf.x.v_WB[1], 0.0])
        speed = float(np.linalg.norm(v_h))
        return None if speed <= 1e-6 else (v_h / speed, speed)

    def _along_track_direction(self) -> tuple[np.ndarray, float, np.ndarray] | None:
        """The VO's along-track error, as the filter sees it: ``(u, speed, j)``, the horizontal
        direction of travel u in W, the horizontal speed, and the row j of the angle across the
        track ``a = j dx`` between u and the direction the error really lies along (the TRUE
        direction of travel, seen through R_WV): ``a = c.dv/|v| - (R_WV dtheta_WV)_z``. None
        while hovering.

        Its variance ``j P j`` adds across the track, where the VO's error is millimetres:
        without it a degree of heading in a turn is a 15-sigma residual, the VO is gated out and
        the filter diverges (seeds 0-9: x 7.5 m). That angle times the along-track error is a
        product of two Gaussians: the innovation has the right variance but heavier tails than
        a Gaussian (tests/test_demo.py: told the true direction, the VO NIS comes inside). The
        white along-track model only (vo_track_length_m 0)."""
        kf = self.kf
        travel = self._horizontal_travel()
        if travel is None:
            return None
        u, speed = travel
        j = np.zeros(kf.P.shape[0])
        j[Idx.v] = np.array([-u[1], u[0], 0.0]) / speed
        j[kf.aug_slice("theta_WV")] = -kf.aug_x["theta_WV"][2]
        return u, speed, j

    def vo_alone_frame(self) -> tuple[float, np.ndarray] | None:
        """``(lambda, T_WV)`` for VO alone: the take-off's values as first applied when the
        filter refines them (anchor states), else the ones in use."""
        if self.anchor is None or self.scale_value is None:
            return None
        lam = self.scale_log[0][1] if self._anchor_states and self.scale_log else self.scale_value
        return lam, self.anchor.T_WV(lam)

    def _apply_scale(self, t_s: float) -> None:
        self.scale_value, self.scale_sigma = self.scale.estimate()
        self.scale_log.append((t_s, self.scale_value, self.scale_sigma))

    def _scale_frame(self, t_s: float, p_VC: np.ndarray, R_VC: np.ndarray, R_WB: np.ndarray) -> _ScaleFrame:
        z = float(self.kf.x.p_WB[2] + (R_WB @ self.calib.T_BC[:3, 3])[2])
        return _ScaleFrame(t_s, np.asarray(p_VC, float), R_VC, z_filter=z)

    def _anchor_at_first(self, segment: int) -> VoAnchor:
        """``T_WV`` from the segment's first frame (DESIGN.md 7 with k0 = the frame that defines V).

        Deviation from DESIGN.md 7 (k0 = first pose after the scale is accepted): V is the camera
        frame of the map's first pose, so the filter's attitude there and ``R_BC`` give ``R_WV``
        with only that frame's VO error (zero for ORB-SLAM, whose first pose is the identity); a
        later frame would carry its whole VO attitude error (the paper's VO: 3-4 deg) into every
        fused pose. The lever arm and ``p_VC(k0)`` enter as DESIGN.md 7 writes them.
        """
        _, R_WB, p_WB, p_VC, R_VC = self._first
        R_BC = self.calib.T_BC[:3, :3]
        return VoAnchor.at_frame(R_WB, p_WB, self.calib.T_BC, p_VC, R_WV_from_frame(R_WB, R_BC, R_VC), segment)

    def R_WV_estimate(self) -> np.ndarray | None:
        """``R_WV`` as the scale pairs use it: from the first frame of the segment."""
        if self._anchor_states and "theta_WV" in self.kf.aug_x:
            return self.kf.aug_x["theta_WV"]
        if self.anchor is not None:
            return self.anchor.R_WV
        if self._first is None:
            return None
        _, R_WB, _, _, R_VC = self._first
        return R_WV_from_frame(R_WB, self.calib.T_BC[:3, :3], R_VC)

    def _new_segment(self) -> None:
        """A new VO map: its own frame and scale; collect pairs again (DESIGN.md section 7)."""
        self.anchor = None
        self._first = None
        if self._anchor_states:
            self.kf.drop_augmented()
        self.scale = ScaleEstimator(self.cfg.scale)
        self._frames.clear()

    # ------------------------------------------------------------ magnetometer

    def push_mag(self, t_s: float, field_B: np.ndarray) -> None:
        c = self.counts["mag"]
        c.read += 1
        if self._late("mag", t_s):
            return
        if not self.use_mag_heading:
            c.unused += 1
            return
        rec = self.kf.update(
            *mag_heading_model(self.kf.x, field_B, self.calib.mag_declination_rad, self.cfg.align.mag_heading_sigma_rad),
            kind="mag_heading",
        )
        c.used += rec.accepted
        c.gated += not rec.accepted
