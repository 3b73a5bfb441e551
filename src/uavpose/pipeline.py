"""The event loop: alignment, then scale, then fusion; output at the IMU rate (DESIGN.md section 8).

:class:`~uavpose.estimator.Estimator` is the streaming API (push samples in time order, read the state); it owns the
ESKF after alignment. :func:`run_pipeline` runs a whole :class:`~uavpose.dataset.Dataset` through
it: the IMU is pushed in batches between measurements (the compiled kernel), each measurement at
its own time (the IMU step split there, the sample interpolated).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .align import AlignmentResult, StaticWindow, find_static_window, fine_alignment
from .config import Config
from .dataset import Dataset
from .errors import FilterError
from .filter.eskf import Eskf, Idx
from .estimator import Estimator, StreamCounts
from .geometry import quat_to_rot, quats_to_rots, rots_to_quats
from .models.range_height import tilt_cosine

__all__ = ["Estimator", "RunResult", "StreamCounts", "run_pipeline"]


@dataclass
class RunResult:
    """Everything a run produced; the CLI writes it, eval reads it."""

    t_s: np.ndarray
    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray
    sigma: np.ndarray  # (N, 15) one-sigma of the error state, DESIGN.md order
    imu_gap: np.ndarray  # (N,) bool
    window: StaticWindow
    estimator: Estimator
    ins_alone: dict[str, np.ndarray]
    vo_world: dict[str, np.ndarray] | None
    snapshots: list[tuple[float, np.ndarray, np.ndarray]]  # (t, nominal x (16), P (15x15)) ~1 Hz, for NEES


def _ground_height(ds: Dataset, align: AlignmentResult, cfg: Config) -> float:
    """Ground z below the origin from the range readings in the static window (0 if none)."""
    if ds.range is None or ds.calib.T_BR is None:
        return 0.0
    w = align.window
    sel = (ds.range.t_s >= w.t_start_s) & (ds.range.t_s <= w.t_end_s) & np.isfinite(ds.range.range_m)
    if not sel.any():
        return 0.0
    R_WB = quat_to_rot(align.filter.x.q_WB)
    T_BR = ds.calib.T_BR
    h = np.median(ds.range.range_m[sel]) * tilt_cosine(R_WB, T_BR)
    return float((R_WB @ T_BR[:3, 3])[2] - h)


def run_pipeline(
    ds: Dataset,
    cfg: Config | None = None,
    align_window: tuple[float, float] | None = None,
    fixed_vo_frame: tuple[float, np.ndarray] | None = None,
) -> RunResult:
    """Align, collect scale pairs, fuse; one output state per IMU sample after alignment.

    ``fixed_vo_frame`` = (lambda, T_WV) skips the scale phase (a calibrated VO, as the paper's
    T_WV; also the consistency tests' matched model)."""
    cfg = cfg or Config()
    window = StaticWindow(*align_window) if align_window else find_static_window(ds.imu, cfg)
    incl = ds.calib.mag_inclination_rad
    alignment = fine_alignment(ds.imu, ds.mag, window, cfg, incl, ds.calib.mag_declination_rad)
    est = Estimator(cfg, ds.calib, alignment, ground_z_m=_ground_height(ds, alignment, cfg),
                    use_range_height=cfg.vision.use_range_height, use_mag_heading=cfg.vision.use_mag_heading,
                    fixed_vo_frame=fixed_vo_frame)
    kf = est.kf
    imu = ds.imu
    k_start = int(np.searchsorted(imu.t_s, kf.t_s, side="right"))
    ins_alone = _ins_alone(kf, imu, k_start)
    events = _measurement_events(ds, kf.t_s, with_mag=est.use_mag_heading, vo_from=window.t_start_s)
    if ds.vo is not None:  # VO poses before the static window: the body was elsewhere, not usable
        n_early = int((ds.vo.t_s < window.t_start_s).sum())
        est.counts["vo"].read += n_early
        est.counts["vo"].unused += n_early
    if ds.mag is not None and not est.use_mag_heading:  # not fused after alignment: counted, not split for
        n_mag = int((ds.mag.t_s > kf.t_s).sum())
        est.counts["mag"].read += n_mag
        est.counts["mag"].unused += n_mag
    n_out = len(imu) - k_start
    out_p = np.empty((n_out, 3)); out_q = np.empty((n_out, 4)); out_v = np.empty((n_out, 3))
    out_ba = np.empty((n_out, 3)); out_bg = np.empty((n_out, 3)); out_sd = np.empty((n_out, 15))
    k = k_start
    snapshots: list[tuple[float, np.ndarray, np.ndarray]] = []
    names = ("range", "vo", "mag")
    for n_done, (t_ev, kind, idx) in enumerate(events):
        k_end = int(np.searchsorted(imu.t_s, t_ev, side="right"))  # IMU first on ties
        if k_end > k:
            o = est.push_imu_batch(imu.t_s[k:k_end], imu.gyro_rad_s[k:k_end], imu.acc_m_s2[k:k_end])
            sl = slice(k - k_start, k_end - k_start)
            out_p[sl], out_q[sl], out_v[sl] = o["p"], o["q"], o["v"]
            out_ba[sl], out_bg[sl] = kf.x.b_a, kf.x.b_g
            out_sd[sl] = np.sqrt(np.maximum(o["P_diag"], 0.0))
            k = k_end
        if k >= len(imu):  # after the last IMU sample: nothing to propagate with; counted
            for _, kind_left, _ in events[n_done:]:
                est.counts[names[kind_left]].read += 1
                est.counts[names[kind_left]].unused += 1
            break
        kf.predict_to(t_ev, imu.t_s[k], imu.gyro_rad_s[k], imu.acc_m_s2[k])
        try:
            if kind == 0:
                est.push_range(t_ev, float(ds.range.range_m[idx]))
            elif kind == 1:
                seg = int(ds.vo.segment[idx])
                est.push_vo(t_ev, ds.vo.p_VC[idx], ds.vo.q_VC[idx], seg)
            else:
                est.push_mag(t_ev, ds.mag.field_B[idx])
        except FilterError:
            est.counts[names[kind]].dropped += 1
        if not snapshots or t_ev - snapshots[-1][0] >= cfg.filter.snapshot_period_s:
            snapshots.append((t_ev, kf.x.as_vector(), kf.P[:Idx.N, :Idx.N].copy()))
    if k < len(imu):
        o = est.push_imu_batch(imu.t_s[k:], imu.gyro_rad_s[k:], imu.acc_m_s2[k:])
        sl = slice(k - k_start, None)
        out_p[sl], out_q[sl], out_v[sl] = o["p"], o["q"], o["v"]
        out_ba[sl], out_bg[sl] = kf.x.b_a, kf.x.b_g
        out_sd[sl] = np.sqrt(np.maximum(o["P_diag"], 0.0))
    t_out = imu.t_s[k_start:]
    gaps = np.r_[False, np.diff(t_out) > cfg.imu.max_gap_periods / cfg.imu.rate_hz]
    return RunResult(t_out, out_p, out_q, out_v, out_ba, out_bg, out_sd, gaps, window, est, ins_alone,
                     _vo_world(ds, est), snapshots)


def _measurement_events(ds: Dataset, t_from: float, with_mag: bool = True,
                        vo_from: float = -np.inf) -> list[tuple[float, int, int]]:
    """(time, kind, index) of every measurement after ``t_from``, in time order; VO from
    ``vo_from`` (the static window's start) to ``t_from``, kept from before the filter starts,
    enters at ``t_from``: the body is still in the window, so the pose there is the pose then."""
    ev: list[tuple[float, int, int]] = []
    if ds.range is not None:
        ev += [(float(t), 0, i) for i, t in enumerate(ds.range.t_s) if t > t_from]
    if ds.vo is not None:
        ev += [(max(float(t), t_from), 1, i) for i, t in enumerate(ds.vo.t_s) if t >= vo_from]
    if ds.mag is not None and with_mag:
        ev += [(float(t), 2, i) for i, t in enumerate(ds.mag.t_s) if t > t_from]
    ev.sort(key=lambda e: (e[0], e[1], e[2]))
    return ev


def _ins_alone(kf: Eskf, imu, k_start: int) -> dict[str, np.ndarray]:
    """INS alone from the aligned state, no updates (the paper's INS row)."""
    twin = Eskf(kf.x, kf.P[:Idx.N, :Idx.N], kf.t_s, kf.gyro_rad_s, kf.acc_m_s2, imu=kf.imu, gravity_m_s2=kf.gravity_m_s2)
    o = twin.predict_batch(imu.t_s[k_start:], imu.gyro_rad_s[k_start:], imu.acc_m_s2[k_start:])
    return {"t_s": imu.t_s[k_start:], "p_WB": o["p"], "q_WB": o["q"]}


def _vo_world(ds: Dataset, est: Estimator) -> dict[str, np.ndarray] | None:
    """VO alone, scaled by the estimated scale and put in W by the filter's ``T_WV``; body poses."""
    if ds.vo is None or est.anchor is None:
        return None
    sel = ds.vo.segment == est.anchor.segment
    lam, T_WV = est.vo_alone_frame()
    R_BC, p_BC = ds.calib.T_BC[:3, :3], ds.calib.T_BC[:3, 3]
    R_VC = quats_to_rots(ds.vo.q_VC[sel])
    R_WB = T_WV[:3, :3] @ R_VC @ R_BC.T
    p_WC = (T_WV[:3, :3] @ (lam * ds.vo.p_VC[sel]).T).T + T_WV[:3, 3]
    p_WB = p_WC - np.einsum("nij,j->ni", R_WB, p_BC)
    return {"t_s": ds.vo.t_s[sel], "p_WB": p_WB, "q_WB": rots_to_quats(R_WB)}
