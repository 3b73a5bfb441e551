"""A recording fed to the streaming estimator in arrival order (docs/design.md 8.1): each
measurement stream delayed, jittered and reordered as configured, seeded; the IMU is the clock.

:func:`start_online` aligns as :func:`uavpose.pipeline.run_pipeline` does (the static window on
the recording's IMU, found as the pipeline finds it) and wraps the estimator it hands over;
:func:`feed` pushes the rest in arrival order and collects one output per IMU sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..aiding.counts import StreamCounts
from ..align import StaticWindow
from ..config import Config
from ..dataset import Dataset
from ..errors import InputError
from ..pipeline import start_estimator, within_sensor_range
from .estimator import OnlineEstimator, OnlineState

MEASUREMENTS = ("range", "vo", "mag")
_CODE = {"imu": 0, "range": 1, "vo": 2, "mag": 3}  # ties of arrival: the IMU first, as the batch loop


@dataclass(frozen=True)
class Delay:
    """How one stream reaches the estimator: ``latency_s`` after its stamp, plus a Gaussian delay
    of ``jitter_s`` (one-sided, the stream's order kept: a bus delays, it does not reorder), plus
    a uniform ``[0, shuffle_s)`` of each sample's own (samples closer than ``shuffle_s`` arrive in
    random order) [s]."""

    latency_s: float = 0.0
    jitter_s: float = 0.0
    shuffle_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("latency_s", "jitter_s", "shuffle_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0.0):
                raise InputError(f"delay.{name}: expected a finite number >= 0, got {v!r}")

    def arrivals(self, t_s: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Arrival times of samples stamped ``t_s``."""
        t = np.asarray(t_s, dtype=float) + self.latency_s
        if self.jitter_s > 0.0:
            t = np.maximum.accumulate(t + np.abs(rng.normal(0.0, self.jitter_s, len(t))))
        if self.shuffle_s > 0.0:
            t = t + rng.uniform(0.0, self.shuffle_s, len(t))
        return t


@dataclass(frozen=True)
class OnlineRun:
    """The outputs of a fed recording, one row per IMU sample pushed and not refused."""

    t_s: np.ndarray
    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray
    sigma: np.ndarray  # (N, 15)
    counts: dict[str, StreamCounts]
    rewinds: int


def start_online(ds: Dataset, cfg: Config | None = None,
                 align_window: tuple[float, float] | StaticWindow | None = None,
                 fixed_vo_frame: tuple[float, np.ndarray] | None = None) -> OnlineEstimator:
    """The streaming estimator as the alignment hands it over (the pipeline's alignment)."""
    cfg = cfg or Config()
    est, window = start_estimator(within_sensor_range(ds, cfg)[0], cfg, align_window, fixed_vo_frame)
    return OnlineEstimator(est, vo_from_s=window.t_start_s)


def arrival_order(ds: Dataset, t_from_s: float, delays: dict[str, Delay] | None = None,
                  seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(arrival time, stream code, row)`` of every IMU sample after ``t_from_s`` and every
    measurement, sorted by arrival (ties: IMU, range, VO, magnetometer, then row)."""
    delays = delays or {}
    unknown = set(delays) - set(MEASUREMENTS)
    if unknown:
        raise InputError(f"delay: unknown stream(s) {sorted(unknown)}; known: {list(MEASUREMENTS)}")
    rng = np.random.default_rng(seed)
    k0 = int(np.searchsorted(ds.imu.t_s, t_from_s, side="right"))
    parts = [(ds.imu.t_s[k0:], np.full(len(ds.imu) - k0, _CODE["imu"]), np.arange(k0, len(ds.imu)))]
    for name in MEASUREMENTS:
        stream = getattr(ds, name)
        if stream is None or len(stream.t_s) == 0:
            continue
        t_arr = delays.get(name, Delay()).arrivals(stream.t_s, rng)
        parts.append((t_arr, np.full(len(t_arr), _CODE[name]), np.arange(len(t_arr))))
    t, code, row = (np.concatenate(a) for a in zip(*parts))
    order = np.lexsort((row, code, t))
    return t[order], code[order], row[order]


def push_sample(online: OnlineEstimator, ds: Dataset, code: int, row: int) -> OnlineState | None:
    """Row ``row`` of the stream ``code`` of :func:`arrival_order` pushed into ``online``; the
    output when it is an IMU sample that gave one."""
    if code == 0:
        return online.push_imu(ds.imu.t_s[row], ds.imu.gyro_rad_s[row], ds.imu.acc_m_s2[row])
    if code == 1:
        online.push_range(ds.range.t_s[row], ds.range.range_m[row])
    elif code == 2:
        online.push_vo(ds.vo.t_s[row], ds.vo.p_VC[row], ds.vo.q_VC[row], int(ds.vo.segment[row]))
    else:
        online.push_mag(ds.mag.t_s[row], ds.mag.field_B[row])
    return None


def feed(online: OnlineEstimator, ds: Dataset, delays: dict[str, Delay] | None = None, seed: int = 0) -> OnlineRun:
    """Push ``ds`` after the estimator's start into ``online`` in arrival order; one output per IMU
    sample, as it was emitted. The measurements still waiting at the end are counted ``unused``."""
    _, code, row = arrival_order(ds, online.t_s, delays, seed)
    out = []
    for c, i in zip(code.tolist(), row.tolist()):
        s = push_sample(online, ds, c, i)
        if s is not None:
            out.append(s)
    counts = online.finish()
    cols = {name: np.array([getattr(s, name) for s in out]).reshape(len(out), -1)
            for name in ("p_WB", "q_WB", "v_WB", "b_a", "b_g", "sigma")}
    return OnlineRun(np.array([s.t_s for s in out]), **cols, counts=counts, rewinds=online.rewinds)
