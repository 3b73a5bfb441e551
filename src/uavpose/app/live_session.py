"""The live session's estimator side (docs/design.md section 15.3), free of sockets: decoded
samples in, the poses to send out, the phase and the status lines.

Phases: ``wait`` (no IMU yet), ``align`` (IMU buffered until a static window has ended: the same
window the offline run finds, :func:`uavpose.align.find_static_window`, once a non-static window
follows it; looked for every ``ALIGN_EVERY_S`` of IMU time in the recent samples only, the config
resolved once), ``scale`` (the estimator started, :func:`uavpose.pipeline.start_estimator`, on the
buffered samples within the sensor's range, wrapped in the streaming estimator
:class:`uavpose.online.OnlineEstimator`; the VO's scale is being estimated: nothing is sent),
``fuse`` (VO poses are fused: a pose is sent at ``rate_hz``). The streaming estimator's output
runs ``lag_s`` behind the newest IMU sample (what arrives within the lag is fused before the
output passes it); a measurement later than that but within the horizon (the larger of
``filter.delay_horizon_s`` and ``lag_s``) is fused at its own stamp by a rewind, an older one is
counted ``late`` by the estimator. The samples buffered before the start are pushed in stamp
order. A stall (no IMU for ``stall_s`` of the companion's clock) stops the output until the IMU
returns. ``reset_counter`` goes up at every VO map segment change and every reset of the VO frame
after fusion began.
"""

from __future__ import annotations

import bisect
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..align import find_static_window
from ..config import Config
from ..dataset import Calibration, Dataset, ImuStream, MagStream, RangeStream, VoStream
from ..errors import InputError
from ..filter.eskf import Idx
from ..io.mavlink import PoseOut, Sample
from ..online import OnlineEstimator, OnlineState
from ..pipeline import beyond_sensor_range, start_estimator, within_sensor_range
from .declination import resolve_declination, with_declination
from .run import range_axis_from_gravity, resolve_config

ALIGN_EVERY_S = 0.5  # how often (IMU time) the static window is looked for


@dataclass(frozen=True)
class LiveOptions:
    rate_hz: float = 50.0  # ODOMETRY rate
    lag_s: float = 0.1  # the output's lag behind the newest IMU sample (OnlineEstimator's lag_s)
    stall_s: float = 0.2  # no IMU for this long (companion clock): output stopped
    now: bool = False  # send the state propagated to the newest IMU sample, not the fused one (lag_s older)
    vo_expected: bool = True  # a VO source is connected (--vo-in)
    config_path: str | None = None


@dataclass
class Buffers:
    """The samples the estimator took, in order (the session's dataset at the end)."""

    imu: list = field(default_factory=list)
    mag: list = field(default_factory=list)
    range: list = field(default_factory=list)
    vo: list = field(default_factory=list)
    attitude: list = field(default_factory=list)


class LiveSession:
    def __init__(self, calib: Calibration, options: LiveOptions) -> None:
        self.calib, self.opt = calib, options
        self.buf = Buffers()
        self.phase = "wait"
        self.cfg: Config | None = None
        self.window = None
        self.online: OnlineEstimator | None = None
        self.status: list[str] = []
        # the estimator counts what it refuses (online.counts); these are the session's own
        self.counts = {"imu_duplicate": 0, "imu_out_of_order": 0, "imu_non_finite": 0, "range_other_orientation": 0}
        self.reset_counter, self._segment, self._vo_t, self._resets = 0, None, -np.inf, 0
        self.sent, self._next_send_s = 0, -np.inf
        self.stalled, self.last_imu_arrival_s = False, None
        self.next_align_try_s = -np.inf
        self._align_from_s = -np.inf  # no static window can start before this (the search's tail)
        self.imu_source: str | None = None
        self.range_axis = "calibration T_BR"

    # ------------------------------------------------------------------ samples in

    def on_sample(self, s: Sample, arrival_s: float) -> PoseOut | None:
        """One decoded sample (autopilot clock); the pose to send now, if any."""
        if s.kind == "imu":
            return self._imu(s, arrival_s)
        if s.kind == "attitude":
            if not self.buf.attitude or s.t_s > self.buf.attitude[-1][0]:
                self.buf.attitude.append((s.t_s, s.a))
            return None
        getattr(self.buf, s.kind).append(s)
        if self.online is not None:
            self._push(s)
        return None

    def _imu(self, s: Sample, arrival_s: float) -> PoseOut | None:
        last = self.buf.imu[-1][0] if self.buf.imu else -np.inf
        if s.t_s <= last:
            self.counts["imu_duplicate" if s.t_s == last else "imu_out_of_order"] += 1
            return None
        if not (np.isfinite(s.t_s) and np.isfinite(s.a).all() and np.isfinite(s.b).all()):
            if self.online is not None:  # refused: counted (imu dropped) and warned by the estimator
                self.online.push_imu(s.t_s, s.a, s.b)
            else:
                self.counts["imu_non_finite"] += 1
            return None
        if self.stalled:
            self.stalled = False
            self.status.append(f"resumed: IMU again at t = {s.t_s:.3f} s")
        self.last_imu_arrival_s = arrival_s
        self.buf.imu.append((s.t_s, s.a, s.b))  # beyond the sensor's range too: the recording as it came
        if self.online is None:
            if self.phase == "wait":
                self.phase, self.next_align_try_s = "align", s.t_s + ALIGN_EVERY_S
                self.status.append("phase align: IMU received, waiting for a static window to end")
            elif s.t_s >= self.next_align_try_s:
                self.next_align_try_s = s.t_s + ALIGN_EVERY_S
                self._try_align()
            return None
        return self._output(self.online.push_imu(s.t_s, s.a, s.b))

    def tick(self, now_s: float) -> None:
        """The companion's clock moved on: a stall stops the output."""
        if (self.online is not None and not self.stalled and self.last_imu_arrival_s is not None
                and now_s - self.last_imu_arrival_s > self.opt.stall_s):
            self.stalled = True
            self.status.append(f"stalled: no IMU for {now_s - self.last_imu_arrival_s:.2f} s; output stopped")

    # ------------------------------------------------------------------ start

    def dataset(self, t0_ns: int = 0) -> Dataset:
        """The samples taken so far as a Dataset on the autopilot's clock (``t_s`` = its seconds)."""
        return Dataset(imu=_imu_stream(self.buf.imu), calib=self.calib, t0_ns=t0_ns, name="uavpose-live",
                       mag=_stream(MagStream, self.buf.mag), range=_stream(RangeStream, self.buf.range),
                       vo=_vo_stream(self.buf.vo))

    def _recent_imu(self, cfg: Config) -> ImuStream:
        """The IMU from the last sample before ``_align_from_s`` on, within the sensor's range."""
        k0 = max(bisect.bisect_left(self.buf.imu, self._align_from_s, key=lambda x: x[0]) - 1, 0)
        imu = _imu_stream(self.buf.imu[k0:])
        ok = ~beyond_sensor_range(imu, cfg)
        return imu if ok.all() else ImuStream(imu.t_s[ok], imu.gyro_rad_s[ok], imu.acc_m_s2[ok])

    def _try_align(self) -> None:
        if self.cfg is None:  # once: the IMU's rate from its first stamps, a VO as the option says
            self.cfg, self.imu_source, _ = resolve_config(self.opt.config_path, self.dataset(),
                                                          has_vo=self.opt.vo_expected)
        cfg, a = self.cfg, self.cfg.align
        imu = self._recent_imu(cfg)
        if len(imu) < 3:
            return
        try:
            window = find_static_window(imu, cfg, origin_s=self.buf.imu[0][0])
        except InputError:  # none yet: one found later starts after this
            self._align_from_s = imu.t_s[-1] - a.min_static_s - 1.5 * a.window_s
            return
        if window.t_end_s + 0.5 * a.window_s >= imu.t_s[-1]:
            self._align_from_s = window.t_start_s
            return  # still static: the window has not ended
        ds = self.dataset()
        ds = with_declination(ds, resolve_declination(ds, "", None))
        if ds.range is not None and ds.calib.T_BR is None:
            ds = dataclasses.replace(ds, calib=dataclasses.replace(ds.calib, T_BR=range_axis_from_gravity(ds, window)))
            self.range_axis = "gravity in the static window (+z_R = -f/|f|, lever arm zero)"
        self.calib, self.window = ds.calib, window
        self._start(ds, window)

    def _start(self, ds: Dataset, window) -> None:
        est = start_estimator(within_sensor_range(ds, self.cfg)[0], self.cfg, window)[0]
        horizon = max(self.cfg.filter.delay_horizon_s, self.opt.lag_s)
        self.online = OnlineEstimator(est, vo_from_s=window.t_start_s, horizon_s=horizon, lag_s=self.opt.lag_s)
        t_start = est.kf.t_s
        self.phase = "scale" if self.opt.vo_expected else "fuse-no-vo"
        self.status.append(f"phase {self.phase}: aligned on [{window.t_start_s:.2f}, {window.t_end_s:.2f}] s"
                           + ("; collecting the VO's scale, nothing sent" if self.opt.vo_expected
                              else "; no VO source: nothing is sent"))
        # what was buffered, in stamp order as it would have arrived (the IMU first at a tie)
        held = [(s.t_s, 1, k, s) for k, s in enumerate(self.buf.range + self.buf.vo + self.buf.mag)]
        imu = [(x[0], 0, k, x) for k, x in enumerate(self.buf.imu) if x[0] > t_start]
        for _, code, _, x in sorted(held + imu, key=lambda e: e[:3]):
            if code:
                self._push(x)
            else:
                self.online.push_imu(*x)

    def _push(self, s: Sample) -> None:
        on = self.online
        if s.kind == "range":
            on.push_range(s.t_s, float(s.a[0]))
        elif s.kind == "vo":
            if s.t_s > self._vo_t:  # the newest pose: a new segment is a new VO map, the pose may jump
                if self._segment is not None and s.segment != self._segment:
                    self.reset_counter += 1
                    self.status.append(f"VO map segment {self._segment} -> {s.segment}: reset_counter {self.reset_counter}")
                self._segment, self._vo_t = s.segment, s.t_s
            on.push_vo(s.t_s, s.a, s.b, s.segment)
        elif s.kind == "mag":
            on.push_mag(s.t_s, s.a)  # counted unused by the estimator when no heading is fused

    # ------------------------------------------------------------------ poses out

    def _output(self, out: OnlineState | None) -> PoseOut | None:
        """The pose to send for the output ``out`` of the IMU sample just pushed (rate, stall, phase)."""
        est = self.online.estimator
        if out is None or est.fusing_since_s is None:
            return None
        if self.phase != "fuse":
            self.phase = "fuse"
            self.status.append(f"phase fuse: VO fused since t = {est.fusing_since_s:.3f} s, scale "
                               f"{est.scale_value:.4f}; sending at {self.opt.rate_hz:g} Hz")
        self._track_resets(est)
        t_due = self.online.t_s if self.opt.now else out.t_s
        if self.stalled or t_due < self._next_send_s - 1e-9:
            return None
        period = 1.0 / self.opt.rate_hz
        self._next_send_s = max(self._next_send_s + period, t_due) if np.isfinite(self._next_send_s) else t_due + period
        pred = self.online.predictor(to_newest=self.opt.now)
        x, P = pred.x, pred.P
        pose = PoseOut(pred.t_s, x[0:3].copy(), x[3:7].copy(), x[7:10].copy(), pred.gyro_rad_s - pred.b_g,
                       P[Idx.p.start:Idx.theta.stop, Idx.p.start:Idx.theta.stop].copy(), P[Idx.v, Idx.v].copy(),
                       self.reset_counter)
        self.sent += 1
        return pose

    def _track_resets(self, est) -> None:
        """A reset of the VO frame (``vision.vo_reset_after_s``) is a jump too (counted once: a
        rewind may take a reset back and make it again)."""
        if len(est.vo_resets) > self._resets:
            self.reset_counter += len(est.vo_resets) - self._resets
            self._resets = len(est.vo_resets)
            self.status.append(f"VO frame reset: reset_counter {self.reset_counter}")

    def finish(self) -> None:
        """The end: what waited in the lag fused, the rest counted (:meth:`OnlineEstimator.finish`)."""
        if self.online is not None:
            self.online.finish()

    def take_status(self) -> list[str]:
        out, self.status = self.status, []
        return out


def _imu_stream(imu: list) -> ImuStream:
    return ImuStream(np.array([x[0] for x in imu]), np.array([x[1] for x in imu]).reshape(-1, 3),
                     np.array([x[2] for x in imu]).reshape(-1, 3))


def _in_order(samples: list[Sample]) -> list[Sample]:
    """Sorted by time (a reordered packet comes in late), one per stamp."""
    out: list[Sample] = []
    for smp in sorted(samples, key=lambda x: x.t_s):
        if not out or smp.t_s > out[-1].t_s:
            out.append(smp)
    return out


def _stream(cls, samples: list[Sample]):
    samples = _in_order(samples)
    if not samples:
        return None
    return cls(np.array([s.t_s for s in samples]), np.array([s.a for s in samples]).reshape(len(samples), -1)
               if cls is MagStream else np.array([float(s.a[0]) for s in samples]))


def _vo_stream(samples: list[Sample]) -> VoStream | None:
    samples = _in_order(samples)
    if not samples:
        return None
    return VoStream(np.array([s.t_s for s in samples]), np.array([s.a for s in samples]),
                    np.array([s.b for s in samples]), np.array([s.segment for s in samples]))


__all__ = ["LiveOptions", "LiveSession"]
