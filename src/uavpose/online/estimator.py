"""The streaming estimator: measurements in arrival order, each fused at its own stamp, one output
per IMU sample at once (docs/design.md 8.1).

:class:`OnlineEstimator` wraps an :class:`~uavpose.estimator.Estimator` after alignment (the
*fusion* estimator) and keeps, for the last ``filter.delay_horizon_s`` of IMU time, the IMU
samples, the measurements and checkpoints of the fusion estimator (generic copies:
:mod:`uavpose.online.checkpoint`). The fusion estimator runs exactly the batch event loop of
:func:`uavpose.pipeline.run_pipeline`: the IMU between two measurements as one batch, each
measurement at its stamp with the IMU step split there; it stands at the last measurement fused.

- A measurement stamped at or after the output's sample (the newest IMU sample, or with a lag
  ``lag_s`` the newest one at least that old) waits for the next one (the step to it is
  interpolated with that sample), then is fused.
- One stamped before the output's sample but after the last one fused is fused at once.
- One stamped before the last one fused: the latest checkpoint before its stamp is restored and
  the IMU and the measurements since are run again in time order (the rewind).
- Older than the horizon: ``late``; stamped beyond the newest IMU sample by more than the
  horizon, or not a finite stamp: ``dropped``. Either is warned once per stream and never fused.

The output of an IMU sample is propagated from the fusion estimator through the buffered IMU by
a core-only twin of its filter (an output predictor): what the aircraft had at that sample, not
rewritten by a later rewind. With a lag, :meth:`OnlineEstimator.push_imu` returns the output of
the sample ``lag_s`` old (every measurement that arrived within the lag fused at its stamp) and
:meth:`OnlineEstimator.predictor` carries it on to the newest sample.
"""

from __future__ import annotations

import bisect
import dataclasses
import logging
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..aiding.counts import StreamCounts
from ..errors import FilterError, InputError
from ..estimator import STREAMS, Estimator
from ..pipeline import EventKind
from .checkpoint import Snapshots
from .imu_buffer import ImuBuffer
from .predictor import OutputPredictor

log = logging.getLogger(__name__)

_START = -1  # the kind of a position that is an IMU sample, before any measurement at its time


@dataclass(frozen=True)
class OnlineState:
    """The output of one IMU sample: the state the estimator had then (docs/design.md 8.1)."""

    t_s: float
    p_WB: np.ndarray
    q_WB: np.ndarray
    v_WB: np.ndarray
    b_a: np.ndarray
    b_g: np.ndarray
    sigma: np.ndarray  # (15,) one-sigma of the core error state, docs/design.md order


class _Event(NamedTuple):
    """A measurement in the buffer; ``(t_s, kind, stamp_s, seq)`` orders them as the batch loop
    does: the time it is fused at, then range, VO, magnetometer, then its own stamp (VO poses of
    the static window are all fused at the estimator's start, in the order of their stamps),
    then arrival."""

    t_s: float
    kind: int
    stamp_s: float
    seq: int
    values: tuple


class _Checkpoint(NamedTuple):
    key: tuple[float, int, float, int]  # the last measurement in it (or an IMU time, kind _START)
    est: Estimator


def _key(ev: _Event) -> tuple[float, int, float, int]:
    return ev[:4]


class OnlineEstimator:
    """Measurements in arrival order, one output per IMU sample (module docstring).

    ``est``: the estimator as the alignment hands it over (:func:`uavpose.pipeline.start_estimator`);
    ``vo_from_s``: the static window's start: VO poses from then to the estimator's start are fused
    at its start (the body is still there), as the batch loop does; ``lag_s`` (at most the horizon):
    the output is that of the newest sample at least this old (module docstring)."""

    def __init__(self, est: Estimator, vo_from_s: float = -math.inf, horizon_s: float | None = None,
                 checkpoint_period_s: float | None = None, lag_s: float = 0.0) -> None:
        f = est.cfg.filter
        self.horizon_s = f.delay_horizon_s if horizon_s is None else float(horizon_s)
        self.lag_s = float(lag_s)
        if not 0.0 <= self.lag_s <= self.horizon_s:
            raise InputError(f"online: the output's lag {lag_s!r} s must be within [0, the horizon {self.horizon_s:g} s]")
        self.checkpoint_period_s = f.checkpoint_period_s if checkpoint_period_s is None else float(checkpoint_period_s)
        self._est = est
        self._t0 = est.kf.t_s
        self._vo_from = float(vo_from_s)
        self._newest = self._t0
        self._out_t = self._t0  # the output's sample: the newest one at least lag_s old
        self._imu = ImuBuffer()
        self._events: list[_Event] = []  # sorted; the first _n_fused are in the fusion estimator
        self._n_fused = 0
        self._seq = 0
        self._key = (self._t0, _START, -math.inf, -1)
        self._snapshots = Snapshots()
        self._checkpoints = [_Checkpoint(self._key, self._snapshots.copy(est))]
        self._own = {s: StreamCounts() for s in STREAMS}  # what never reached the fusion estimator
        self._warned: set[tuple[str, str]] = set()
        self.rewinds = 0
        self._twin = self._output_twin()[0]

    # ------------------------------------------------------------ what it holds

    @property
    def t_s(self) -> float:
        """The newest IMU sample's time."""
        return self._newest

    @property
    def output_t_s(self) -> float:
        """The time of the output's sample (:attr:`t_s` without a lag)."""
        return self._out_t

    @property
    def estimator(self) -> Estimator:
        """The fusion estimator, standing at the last measurement fused (its scale, anchor, innovations)."""
        return self._est

    @property
    def pending(self) -> int:
        """Measurements waiting for the IMU sample after their stamp."""
        return len(self._events) - self._n_fused

    @property
    def buffered(self) -> dict[str, int]:
        """What the buffer holds: IMU samples, measurements (fused inside the horizon or waiting), checkpoints."""
        return {"imu": len(self._imu), "measurements": len(self._events), "checkpoints": len(self._checkpoints)}

    @property
    def counts(self) -> dict[str, StreamCounts]:
        """Per stream ``read = used + gated + unused + late + dropped``; a pending measurement is
        counted ``unused`` until it is fused."""
        out = {}
        for s in STREAMS:
            c = dataclasses.replace(self._own[s])
            if s != "imu":
                for name in ("read", "used", "gated", "unused", "late", "dropped"):
                    setattr(c, name, getattr(c, name) + getattr(self._est.counts[s], name))
            out[s] = c
        for ev in self._events[self._n_fused:]:
            out[EventKind(ev.kind).stream].read += 1
            out[EventKind(ev.kind).stream].unused += 1
        return out

    # ------------------------------------------------------------ the IMU

    def push_imu(self, t_s: float, gyro_rad_s, acc_m_s2) -> OnlineState | None:
        """One IMU sample; returns the output of the sample ``lag_s`` old, this one without a lag (None:
        the sample was refused, counted and warned, or with a lag it brought no newer sample to that age)."""
        c = self._own["imu"]
        c.read += 1
        sample = self._imu_sample(t_s, gyro_rad_s, acc_m_s2)
        if sample is None:
            c.dropped += 1
            return None
        c.used += 1
        t, gyro, acc = sample
        self._imu.append(t, gyro, acc)
        self._newest = t
        state = self._advance_output(t - self.lag_s + 1e-9 if self.lag_s > 0.0 else t)  # 1 ns: not a sample late by rounding
        if self._checkpoints[1:2] and self._checkpoints[1].key[0] < t - self.horizon_s \
                or self._est.kf.t_s < t - 2.0 * self.horizon_s:
            self._prune()
        return state

    def _advance_output(self, t_s: float) -> OnlineState | None:
        """The output's sample moved on to the newest one at or before ``t_s``: fuse what waited
        for it; its output (None: it did not move)."""
        k1 = self._imu.after(t_s)
        t_out = self._imu.sample(k1 - 1)[0] if k1 > 0 else self._out_t
        if t_out <= self._out_t:
            return None
        k0 = self._imu.after(self._out_t)
        self._out_t = t_out
        if self._fuse_ready():
            self._twin, out = self._output_twin()
        else:
            out = self._twin.propagate(*self._imu.span(k0, k1))
        p, q, v, P_diag = out
        return OnlineState(t_out, p, q, v, self._twin.b_a, self._twin.b_g, np.sqrt(np.maximum(P_diag, 0.0)))

    def predictor(self, to_newest: bool = False) -> OutputPredictor:
        """A copy of the output predictor at the output's sample (its full core covariance);
        ``to_newest``: carried on through the lag's samples to the newest one (INS only)."""
        twin = self._twin.copy()
        if to_newest:
            twin.propagate(*self._imu.span(self._imu.after(twin.t_s), len(self._imu)))
        return twin

    def _imu_sample(self, t_s, gyro_rad_s, acc_m_s2) -> tuple[float, np.ndarray, np.ndarray] | None:
        """The sample as floats, or None (warned once per reason) when it cannot be integrated."""
        try:
            t = float(t_s)
            gyro = np.array(gyro_rad_s, dtype=float).reshape(3)
            acc = np.array(acc_m_s2, dtype=float).reshape(3)
        except (TypeError, ValueError):
            return self._refuse("imu", "malformed", "a sample that is not a time and two 3-vectors")
        if not (math.isfinite(t) and np.isfinite(gyro).all() and np.isfinite(acc).all()):
            return self._refuse("imu", "non-finite", f"a non-finite sample at t = {t!r} s")
        if t <= self._newest:
            return self._refuse("imu", "back", f"t = {t:.6f} s is not after the newest sample ({self._newest:.6f} s)")
        cfg = self._est.cfg.imu
        if (np.abs(gyro) > cfg.gyro_range_rad_s).any() or (np.abs(acc) > cfg.acc_range_m_s2).any():
            return self._refuse("imu", "range", f"a sample beyond the sensor's range at t = {t:.3f} s")
        return t, gyro, acc

    def _refuse(self, stream: str, reason: str, what: str) -> None:
        """Warn once per stream and reason; the caller counts."""
        if (stream, reason) not in self._warned:
            self._warned.add((stream, reason))
            log.warning("%s: %s, not fused (further ones are counted, not logged)", stream, what)
        return None

    # ------------------------------------------------------------ measurements

    def push_range(self, t_s: float, range_m: float) -> None:
        """A range reading [m] stamped ``t_s`` (NaN: no valid echo)."""
        try:
            values = (float(range_m),)
        except (TypeError, ValueError):
            values = None
        self._arrive(EventKind.RANGE, t_s, values)

    def push_vo(self, t_s: float, p_VC, q_VC, segment: int = 0) -> None:
        """A VO camera pose in V stamped ``t_s`` (its image time)."""
        try:
            values = (np.array(p_VC, dtype=float).reshape(3), np.array(q_VC, dtype=float).reshape(4), int(segment))
        except (TypeError, ValueError):
            values = None
        self._arrive(EventKind.VO, t_s, values)

    def push_mag(self, t_s: float, field_B) -> None:
        """A magnetometer sample in B stamped ``t_s``."""
        try:
            values = (np.array(field_B, dtype=float).reshape(3),)
        except (TypeError, ValueError):
            values = None
        self._arrive(EventKind.MAG, t_s, values)

    def _arrive(self, kind: EventKind, t_s, values: tuple | None) -> None:
        stream = kind.stream
        c = self._own[stream]
        stamp = t = self._stamp(stream, t_s, values)
        if t is None:
            c.read += 1
            c.dropped += 1
            return
        if kind is EventKind.VO and self._vo_from <= t <= self._t0:
            t = self._t0  # the body is still in the static window (docs/design.md 8)
        elif t <= self._t0 or (kind is EventKind.MAG and not self._est.use_mag_heading):
            c.read += 1  # before the estimator's start, or a heading not fused: never fused
            c.unused += 1
            return
        if t < self._newest - self.horizon_s:
            c.read += 1
            c.late += 1
            self._refuse(stream, "late", f"stamp t = {t:.3f} s older than the horizon "
                                         f"({self.horizon_s:g} s before the newest IMU sample, {self._newest:.3f} s)")
            return
        self._insert(_Event(t, int(kind), stamp, self._seq, values))
        self._seq += 1

    def _stamp(self, stream: str, t_s, values: tuple | None) -> float | None:
        """The stamp as a float, or None (warned once) for one that cannot be fused."""
        if values is None:
            return self._refuse(stream, "malformed", "a measurement of the wrong shape")
        try:
            t = float(t_s)
        except (TypeError, ValueError):
            t = math.nan
        if not math.isfinite(t):
            return self._refuse(stream, "non-finite", f"a non-finite stamp {t_s!r}")
        if t > self._newest + self.horizon_s:
            return self._refuse(stream, "future", f"stamp t = {t:.3f} s beyond the newest IMU sample "
                                                  f"({self._newest:.3f} s) by more than the horizon ({self.horizon_s:g} s)")
        return t

    def _insert(self, ev: _Event) -> None:
        """Into the buffer; fused now when the output has passed its stamp, by a rewind if needed."""
        if ev.t_s >= self._out_t:
            bisect.insort(self._events, ev, key=_key)  # waits for the next IMU sample
            return
        if _key(ev) < self._key:
            self._rewind(_key(ev))
        bisect.insort(self._events, ev, key=_key)
        self._fuse_ready()
        self._twin = self._output_twin()[0]

    def _rewind(self, key: tuple[float, int, float, int]) -> None:
        """Back to the latest checkpoint before ``key``; what came after it is fused again."""
        i = bisect.bisect_left(self._checkpoints, key, key=lambda c: c.key) - 1
        ck = self._checkpoints[i]
        del self._checkpoints[i + 1:]
        self._est = self._snapshots.copy(ck.est)
        self._key = ck.key
        self._n_fused = bisect.bisect_right(self._events, ck.key, key=_key)
        self.rewinds += 1

    # ------------------------------------------------------------ the fusion estimator

    def _fuse_ready(self) -> bool:
        """Fuse, in order, the buffered measurements stamped before the output's sample;
        whether any was."""
        n0 = self._n_fused
        while self._n_fused < len(self._events) and self._events[self._n_fused].t_s < self._out_t:
            ev = self._events[self._n_fused]
            self._fuse(ev)
            self._n_fused += 1
            self._key = _key(ev)
            if ev.t_s - self._checkpoints[-1].key[0] >= self.checkpoint_period_s:
                self._checkpoints.append(_Checkpoint(self._key, self._snapshots.copy(self._est)))
        return self._n_fused > n0

    def _fuse(self, ev: _Event) -> None:
        """The batch loop's step (:func:`uavpose.pipeline.run_pipeline`): the IMU up to the stamp
        as one batch, the step to it interpolated with the next sample, the measurement."""
        est, imu = self._est, self._imu
        k0, k1 = imu.after(est.kf.t_s), imu.after(ev.t_s)
        if k1 > k0:
            est.push_imu_batch(*imu.span(k0, k1))
        t_next, gyro_next, acc_next = imu.sample(k1)
        est.kf.predict_to(ev.t_s, t_next, gyro_next, acc_next)
        kind = EventKind(ev.kind)
        try:
            if kind is EventKind.RANGE:
                est.push_range(ev.t_s, ev.values[0])
            elif kind is EventKind.VO:
                est.push_vo(ev.t_s, *ev.values)
            else:
                est.push_mag(ev.t_s, ev.values[0])
        except FilterError as e:  # as the batch loop: updates are refused in aiding, this is the rest
            est.counts[kind.stream].dropped += 1
            log.warning("%s at t = %.3f s dropped, the filter failed on it: %s", kind.stream, ev.t_s, e)

    def _output_twin(self) -> tuple[OutputPredictor, tuple | None]:
        """The output predictor from the fusion filter, through the buffered IMU to the output's
        sample, and that sample's output (None: no sample after the fusion filter)."""
        twin = OutputPredictor(self._est.kf)
        return twin, twin.propagate(*self._imu.span(self._imu.after(twin.t_s), self._imu.after(self._out_t)))

    def _prune(self) -> None:
        """Forget what no measurement inside the horizon can need: checkpoints but the latest one
        before the horizon's edge, the measurements in it, the IMU up to it. A fusion estimator
        that has fused nothing for two horizons is propagated to the edge (a batch split the
        batch loop does not make), so the buffer stays bounded without measurements."""
        edge = self._newest - self.horizon_s
        if self._est.kf.t_s < edge - self.horizon_s:
            k = self._imu.after(edge)
            k0 = self._imu.after(self._est.kf.t_s)
            if k > k0:
                self._est.push_imu_batch(*self._imu.span(k0, k))
                self._key = (self._est.kf.t_s, _START, -math.inf, -1)
                self._checkpoints.append(_Checkpoint(self._key, self._snapshots.copy(self._est)))
        cks = self._checkpoints
        while len(cks) > 1 and cks[1].key[0] < edge:
            cks.pop(0)
        n = bisect.bisect_right(self._events, cks[0].key, key=_key)
        if n:
            del self._events[:n]
            self._n_fused -= n
        self._imu.drop_through(cks[0].key[0])

    def finish(self) -> dict[str, StreamCounts]:
        """The end of the data: the output is carried to the newest sample (what waited in the lag
        fused); measurements still waiting are never fused (``unused``, as the batch loop counts
        those after the last IMU sample); returns the counts."""
        self._advance_output(self._newest)
        for ev in self._events[self._n_fused:]:
            c = self._own[EventKind(ev.kind).stream]
            c.read += 1
            c.unused += 1
        del self._events[self._n_fused:]
        return self.counts
