"""The event loop: alignment, then scale, then fusion; output at the IMU rate (docs/design.md section 8).

:class:`~uavpose.estimator.Estimator` is the streaming API (push samples in time order, read the state); it owns the
ESKF after alignment. :func:`run_pipeline` runs a whole :class:`~uavpose.dataset.Dataset` through
it: the IMU is pushed in batches between measurements (the compiled kernel), each measurement at
its own time (the IMU step split there, the sample interpolated). What the run produced comes back
as a :class:`RunResult` of plain records, copied from the estimator once at the end.
:func:`uavpose.replay.replay_scale_phase` runs it again over the scale phase (an offline option).
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from .aiding.scale import ScalePair
from .aiding.still import StillPlan, plan_stillness
from .aiding.vo_frame import VoAnchor
from .align import AlignmentResult, StaticWindow
from .align_motion import align, as_window, find_alignment_window
from .config import Config
from .dataset import Dataset, ImuStream
from .errors import FilterError, InputError
from .filter.eskf import Eskf, Idx, Innovation
from .estimator import Estimator, StreamCounts
from .geometry import quat_to_rot, quats_to_rots, rots_to_quats
from .models.range_height import tilt_cosine

log = logging.getLogger(__name__)

__all__ = ["AlignmentRecord", "EventKind", "MeasurementEvent", "RunResult", "ScaleRecord", "StreamCounts",
           "beyond_sensor_range", "measurement_events", "run_estimator", "run_pipeline",
           "start_estimator", "within_sensor_range"]


class EventKind(IntEnum):
    """A measurement's stream. The values order measurements that share a time stamp: range,
    then VO, then magnetometer, then stillness (after the IMU, which is pushed up to and including that time)."""

    RANGE = 0
    VO = 1
    MAG = 2
    ZUPT = 3  # the IMU still over the window ending at that sample (aiding/still.py)

    @property
    def stream(self) -> str:
        """The stream's name in :attr:`RunResult.counts`."""
        return self.name.lower()


class MeasurementEvent(NamedTuple):
    """One measurement of the event loop, at the time the filter takes it."""

    t_s: float
    kind: EventKind
    index: int  # row in the stream


@dataclass(frozen=True)
class ScaleRecord:
    """The scale as the run left it (docs/design.md section 6): the take-off's WLS and what was applied."""

    value: float | None  # lambda in use at the end [m per VO unit]; None: never accepted
    sigma: float  # standard error of ``value`` (NaN when fixed by calibration)
    accepted: bool
    accepted_wide: bool  # accepted once the climb was over, sigma above max_rel_sigma
    log: tuple[tuple[float, float, float], ...]  # (t_s, lambda, sigma) as applied
    pairs: tuple[ScalePair, ...]  # the current VO segment's height pairs, used or not
    history: tuple[tuple[float, float, float, int], ...]  # (t_s, lambda, sigma, n) after each used pair
    weights: np.ndarray  # WLS weights of the used pairs, oldest first
    n_used: int
    wls: tuple[float, float]  # (lambda, sigma) of the WLS over the used pairs
    fusing_since_s: float | None  # time of the first VO pose fused; None: never

    @property
    def value_or_wls(self) -> tuple[float, float]:
        """``(lambda, sigma)`` in use, or the WLS one while not accepted."""
        return self.wls if self.value is None else (self.value, self.sigma)


@dataclass(frozen=True)
class AlignmentRecord:
    """The static window and what the alignment used (docs/design.md section 5)."""

    window: StaticWindow
    used_magnetometer: bool


@dataclass(frozen=True)
class RunResult:
    """Everything a run produced, as plain records; the CLI writes it, eval reads it."""

    t_s: np.ndarray
    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray
    sigma: np.ndarray  # (N, 15) one-sigma of the error state, docs/design.md order
    imu_gap: np.ndarray  # (N,) bool
    alignment: AlignmentRecord
    counts: dict[str, StreamCounts]  # per stream: read = used + gated + unused + late + dropped
    update_counts: dict[str, dict[str, int]]  # per update type: accepted, gated (from the innovations)
    innovations: tuple[Innovation, ...]
    scale: ScaleRecord
    anchor: VoAnchor | None  # T_WV's anchor of the VO segment in use at the end
    fusion_anchor: VoAnchor | None  # the anchor as fusion began, before any map reset moved it
    vo_alone_frame: tuple[float, np.ndarray] | None  # (lambda, T_WV) for VO alone
    vo_resets: tuple[float, ...]  # times V was anchored again after a long VO rejection (vision.vo_reset_after_s)
    range_stuck_at: tuple[float, ...]  # times a stuck range sensor was detected (vision.range_stuck_s)
    covariance_repairs: int  # predictions whose covariance had to be repaired (Eskf._healthy)
    config: Config
    ins_alone: dict[str, np.ndarray]
    vo_world: dict[str, np.ndarray] | None
    snapshots: tuple[tuple[float, np.ndarray, np.ndarray], ...]  # (t, nominal x (16), P (15x15)) ~1 Hz, for NEES
    time_offset: tuple[tuple[float, float, float], ...] = ()  # (t, t_d, sigma) [s] after each accepted VO pose (3.9)
    stillness: dict = dataclasses.field(default_factory=dict)  # StillPlan.record: the stillness updates


def _ground_height(ds: Dataset, alignment: AlignmentResult, cfg: Config) -> float:
    """Ground z below the origin from the range readings in the static window (in motion: its
    last quarter, below the filter's height there); 0 if none."""
    if ds.range is None or ds.calib.T_BR is None:
        return 0.0
    w = alignment.window
    t0 = w.t_end_s - 0.25 * (w.t_end_s - w.t_start_s) if w.in_motion else w.t_start_s
    sel = (ds.range.t_s >= t0) & (ds.range.t_s <= w.t_end_s) & np.isfinite(ds.range.range_m)
    if not sel.any():
        return 0.0
    x = alignment.filter.x
    R_WB = quat_to_rot(x.q_WB)
    T_BR = ds.calib.T_BR
    h = np.median(ds.range.range_m[sel]) * tilt_cosine(R_WB, T_BR)
    return float((x.p_WB[2] if w.in_motion else 0.0) + (R_WB @ T_BR[:3, 3])[2] - h)


def run_pipeline(
    ds: Dataset,
    cfg: Config | None = None,
    align_window: tuple[float, float] | StaticWindow | None = None,
    fixed_vo_frame: tuple[float, np.ndarray] | None = None,
    reference_update: bool = False,
) -> RunResult:
    """Align, collect scale pairs, fuse; one output state per IMU sample after alignment.

    ``fixed_vo_frame`` = (lambda, T_WV) skips the scale phase (a calibrated VO, as the paper's
    T_WV; also the consistency tests' matched model). ``reference_update``: every update by the
    readable numpy routine instead of the compiled one (the same to 1e-12; benchmarks, tests)."""
    return run_estimator(ds, cfg, align_window, fixed_vo_frame, reference_update)[0]


def run_estimator(
    ds: Dataset,
    cfg: Config | None = None,
    align_window: tuple[float, float] | StaticWindow | None = None,
    fixed_vo_frame: tuple[float, np.ndarray] | None = None,
    reference_update: bool = False,
) -> tuple[RunResult, Estimator]:
    """:func:`run_pipeline`, and the estimator as the data left it (to push more samples into)."""
    cfg = cfg or Config()
    ds, n_corrupt = within_sensor_range(ds, cfg)
    est, window = start_estimator(ds, cfg, align_window, fixed_vo_frame)
    alignment, still = est.alignment, est.still_plan
    est.kf.reference_update = reference_update
    imu = ds.imu
    k_start = int(np.searchsorted(imu.t_s, est.kf.t_s, side="right"))
    ins_alone = _ins_alone(est.kf, imu, k_start)
    events = measurement_events(ds, est.kf.t_s, with_mag=est.use_mag_heading, vo_from=window.t_start_s, still_rows=still.rows)
    _count_unfused(ds, est, window.t_start_s)
    est.counts["imu"].read += n_corrupt
    est.counts["imu"].dropped += n_corrupt
    out = _Outputs(len(imu) - k_start)
    snapshots = _run_events(ds, est, events, out, k_start, cfg.filter.snapshot_period_s, still)
    out.finish()
    t_out = imu.t_s[k_start:]
    gaps = np.r_[False, np.diff(t_out) > cfg.imu.max_gap_periods / cfg.imu.rate_hz]
    res = RunResult(
        t_out, out.p, out.q, out.v, out.b_a, out.b_g, out.sigma, gaps,
        AlignmentRecord(window, est.alignment.used_magnetometer),
        counts={k: dataclasses.replace(c) for k, c in est.counts.items()},
        update_counts=est.kf.counts,
        innovations=tuple(est.kf.innovations), scale=_scale_record(est), anchor=est.anchor,
        fusion_anchor=est.fusion_anchor,
        vo_alone_frame=est.vo_alone_frame(), vo_resets=tuple(est.vo_resets),
        range_stuck_at=tuple(est.range_stuck_at), covariance_repairs=est.kf.covariance_repairs, config=cfg, ins_alone=ins_alone, vo_world=_vo_world(ds, est),
        snapshots=tuple(snapshots), time_offset=tuple(est.time_offset_log), stillness=still.record(cfg))
    return res, est


def start_estimator(ds: Dataset, cfg: Config, align_window: tuple[float, float] | StaticWindow | None = None,
                    fixed_vo_frame: tuple[float, np.ndarray] | None = None) -> tuple[Estimator, StaticWindow]:
    """The estimator as the alignment hands it over (docs/design.md section 8, step 1) and the
    static window; ``ds`` already :func:`within_sensor_range`."""
    window = as_window(align_window) if align_window else find_alignment_window(ds.imu, cfg)
    alignment = align(ds.imu, ds.mag, window, cfg, ds.calib.mag_inclination_rad, ds.calib.mag_declination_rad)
    still = plan_stillness(ds.imu, cfg, (window.t_start_s, window.t_end_s, window.in_motion), alignment.filter.x.b_g,
                           alignment.filter.t_s, ds.vo is not None, ds.range is not None)
    est = Estimator(cfg, ds.calib, alignment, ground_z_m=_ground_height(ds, alignment, cfg),
                    use_range_height=cfg.vision.use_range_height, use_mag_heading=cfg.vision.use_mag_heading,
                    fixed_vo_frame=fixed_vo_frame, still_plan=still)
    return est, window


def beyond_sensor_range(imu: ImuStream, cfg: Config) -> np.ndarray:
    """Which IMU samples are beyond any UAV IMU's range (``imu.gyro_range_rad_s``,
    ``imu.acc_range_m_s2``): corrupt values, one of which would throw the INS kilometres."""
    return ((np.abs(imu.gyro_rad_s) > cfg.imu.gyro_range_rad_s).any(axis=1)
            | (np.abs(imu.acc_m_s2) > cfg.imu.acc_range_m_s2).any(axis=1))


def within_sensor_range(ds: Dataset, cfg: Config) -> tuple[Dataset, int]:
    """``ds`` without the IMU samples :func:`beyond_sensor_range`, and how many there were (warned);
    the filter integrates across the gap they leave."""
    imu = ds.imu
    bad = beyond_sensor_range(imu, cfg)
    n = int(bad.sum())
    if n == 0:
        return ds, 0
    if n == len(imu):
        raise InputError(f"imu: every sample is beyond the sensor's range (|gyro| > {cfg.imu.gyro_range_rad_s:.1f} rad/s "
                         f"or |acc| > {cfg.imu.acc_range_m_s2:.1f} m/s^2): wrong units?")
    i = int(np.argmax(bad))
    log.warning("imu: %d sample(s) beyond the sensor's range skipped (first at t = %.3f s: gyro %s rad/s, acc %s m/s^2)",
                n, imu.t_s[i], np.array2string(imu.gyro_rad_s[i], precision=3), np.array2string(imu.acc_m_s2[i], precision=3))
    keep = ~bad
    return dataclasses.replace(ds, imu=ImuStream(imu.t_s[keep], imu.gyro_rad_s[keep], imu.acc_m_s2[keep])), n


def _count_unfused(ds: Dataset, est: Estimator, t_window_s: float) -> None:
    """Samples the event loop never pushes, counted read and unused."""
    if ds.vo is not None:  # VO poses before the static window: the body was elsewhere, not usable
        n_early = int((ds.vo.t_s < t_window_s).sum())
        est.counts["vo"].read += n_early
        est.counts["vo"].unused += n_early
    if ds.mag is not None and not est.use_mag_heading:  # not fused after alignment: counted, not split for
        n_mag = int((ds.mag.t_s > est.kf.t_s).sum())
        est.counts["mag"].read += n_mag
        est.counts["mag"].unused += n_mag


class _Outputs:
    """The per-IMU-sample output arrays, filled batch by batch; ``sigma`` holds the variances
    until :meth:`finish` takes their square roots (once, not per batch)."""

    def __init__(self, n: int) -> None:
        self.p, self.q, self.v = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, 3))
        self.b_a, self.b_g, self.sigma = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 15))

    def put(self, sl: slice, o: dict[str, np.ndarray], kf: Eskf) -> None:
        self.p[sl], self.q[sl], self.v[sl] = o["p"], o["q"], o["v"]
        self.b_a[sl], self.b_g[sl] = kf.x.b_a, kf.x.b_g
        self.sigma[sl] = o["P_diag"]

    def finish(self) -> None:
        np.sqrt(np.maximum(self.sigma, 0.0, out=self.sigma), out=self.sigma)


def _run_events(ds: Dataset, est: Estimator, events: list[MeasurementEvent], out: _Outputs, k_start: int,
                snapshot_period_s: float, still: StillPlan) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """Push the IMU up to each measurement, then the measurement; the IMU left after the last one.
    Returns the ~1 Hz snapshots of the state and its covariance."""
    imu, kf = ds.imu, est.kf
    k = k_start
    snapshots: list[tuple[float, np.ndarray, np.ndarray]] = []
    ends = np.searchsorted(imu.t_s, [ev.t_s for ev in events], side="right").tolist()  # IMU first on ties
    for n_done, (ev, k_end) in enumerate(zip(events, ends)):
        if k_end > k:
            o = est.push_imu_batch(imu.t_s[k:k_end], imu.gyro_rad_s[k:k_end], imu.acc_m_s2[k:k_end])
            out.put(slice(k - k_start, k_end - k_start), o, kf)
            k = k_end
        if k >= len(imu):  # after the last IMU sample: nothing to propagate with; counted
            for left in events[n_done:]:
                est.counts[left.kind.stream].read += 1
                est.counts[left.kind.stream].unused += 1
            break
        kf.predict_to(ev.t_s, imu.t_s[k], imu.gyro_rad_s[k], imu.acc_m_s2[k])
        try:
            _push(ds, est, ev, still)
        except FilterError as e:  # updates are refused in aiding (fuse_or_refuse); this is the rest
            est.counts[ev.kind.stream].dropped += 1
            log.warning("%s at t = %.3f s dropped, the filter failed on it: %s", ev.kind.stream, ev.t_s, e)
        if not snapshots or ev.t_s - snapshots[-1][0] >= snapshot_period_s:
            snapshots.append((ev.t_s, kf.x.as_vector(), kf.P[:Idx.N, :Idx.N].copy()))
    if k < len(imu):
        o = est.push_imu_batch(imu.t_s[k:], imu.gyro_rad_s[k:], imu.acc_m_s2[k:])
        out.put(slice(k - k_start, None), o, kf)
    return snapshots


def _push(ds: Dataset, est: Estimator, ev: MeasurementEvent, still: StillPlan) -> None:
    """One measurement into the estimator, at the filter's current time ``ev.t_s``."""
    if ev.kind is EventKind.ZUPT:
        est.push_zupt(ev.t_s, still.gyro_mean[ev.index])
    elif ev.kind is EventKind.RANGE:
        est.push_range(ev.t_s, float(ds.range.range_m[ev.index]))
    elif ev.kind is EventKind.VO:
        est.push_vo(ev.t_s, ds.vo.p_VC[ev.index], ds.vo.q_VC[ev.index], int(ds.vo.segment[ev.index]))
    else:
        est.push_mag(ev.t_s, ds.mag.field_B[ev.index])


def measurement_events(ds: Dataset, t_from: float, with_mag: bool = True, vo_from: float = -np.inf,
                       still_rows: np.ndarray | None = None) -> list[MeasurementEvent]:
    """Every measurement after ``t_from``, in time order (ties: by :class:`EventKind`, then row);
    VO from ``vo_from`` (the static window's start) to ``t_from``, kept from before the filter
    starts, enters at ``t_from``: the body is still in the window, so the pose there is the pose then.
    ``still_rows``: the IMU samples after which a stillness update is made (aiding/still.py)."""
    t_parts, kinds, rows = [], [], []

    def add(t_s: np.ndarray, kind: EventKind, sel: np.ndarray) -> None:
        idx = np.flatnonzero(sel)
        t_parts.append(np.asarray(t_s, dtype=float)[idx])
        kinds.append(np.full(len(idx), int(kind)))
        rows.append(idx)

    if ds.range is not None:
        add(ds.range.t_s, EventKind.RANGE, ds.range.t_s > t_from)
    if ds.vo is not None:
        add(np.maximum(ds.vo.t_s, t_from), EventKind.VO, ds.vo.t_s >= vo_from)
    if ds.mag is not None and with_mag:
        add(ds.mag.t_s, EventKind.MAG, ds.mag.t_s > t_from)
    if still_rows is not None and len(still_rows):
        t_parts.append(ds.imu.t_s[still_rows])
        kinds.append(np.full(len(still_rows), int(EventKind.ZUPT)))
        rows.append(np.asarray(still_rows))
    if not t_parts:
        return []
    t, kind, row = np.concatenate(t_parts), np.concatenate(kinds), np.concatenate(rows)
    order = np.lexsort((row, kind, t))
    kinds_by_value = tuple(EventKind)  # indexed by value: EventKind(k) per event costs a lookup each
    return [MeasurementEvent(ti, kinds_by_value[ki], ri)
            for ti, ki, ri in zip(t[order].tolist(), kind[order].tolist(), row[order].tolist())]


def _ins_alone(kf: Eskf, imu, k_start: int) -> dict[str, np.ndarray]:
    """INS alone from the aligned state, no updates (the paper's INS row)."""
    twin = Eskf(kf.x, kf.P[:Idx.N, :Idx.N], kf.t_s, kf.gyro_rad_s, kf.acc_m_s2, imu=kf.imu, gravity_m_s2=kf.gravity_m_s2)
    o = twin.predict_batch(imu.t_s[k_start:], imu.gyro_rad_s[k_start:], imu.acc_m_s2[k_start:])
    return {"t_s": imu.t_s[k_start:], "p_WB": o["p"], "q_WB": o["q"]}


def _scale_record(est: Estimator) -> ScaleRecord:
    sc = est.scale
    return ScaleRecord(est.scale_value, est.scale_sigma, est.scale_value is not None, est.scale_accepted_wide,
                       tuple(est.scale_log), tuple(sc.pairs), tuple(sc.history), sc.weights(), sc.n_used,
                       sc.estimate(), est.fusing_since_s)


def _vo_world(ds: Dataset, est: Estimator) -> dict[str, np.ndarray] | None:
    """VO alone, scaled by the estimated scale and put in W by the filter's ``T_WV``; body poses,
    stamped on the IMU clock by the final t_d (docs/design.md 3.9)."""
    if ds.vo is None or est.anchor is None:
        return None
    sel = ds.vo.segment == est.anchor.segment
    lam, T_WV = est.vo_alone_frame()
    R_BC, p_BC = ds.calib.T_BC[:3, :3], ds.calib.T_BC[:3, 3]
    R_VC = quats_to_rots(ds.vo.q_VC[sel])
    R_WB = T_WV[:3, :3] @ R_VC @ R_BC.T
    p_WC = (T_WV[:3, :3] @ (lam * ds.vo.p_VC[sel]).T).T + T_WV[:3, 3]
    p_WB = p_WC - np.einsum("nij,j->ni", R_WB, p_BC)
    return {"t_s": ds.vo.t_s[sel] + est.vision.time_offset.value_s, "p_WB": p_WB, "q_WB": rots_to_quats(R_WB)}
