"""Pairs of height changes for the monocular scale (docs/design.md section 6): VO frames wait for the
range sensor's height at their time, and frames ``pair_dt_s`` apart make a pair."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..config import ScaleConfig
from .scale import ScaleEstimator, ScalePair


@dataclass
class ScaleFrame:
    """A VO frame waiting for its height."""

    t_s: float
    p_VC: np.ndarray
    R_VC: np.ndarray
    z_filter: float = 0.0  # camera height in W from the range-aided filter at t_s [m]
    h_C: float | None = None  # camera height used for the pair [m]; None until known valid


class ScalePairs:
    """The queue of VO frames and the last range height; makes pairs as heights arrive."""

    STALE_S = 0.2  # a frame that got no valid height within this is dropped [s]

    def __init__(self, cfg: ScaleConfig) -> None:
        self.cfg = cfg
        self.frames: list[ScaleFrame] = []
        self.last_range: tuple[float, float | None] | None = None
        self.max_queued = int(4 * cfg.pair_dt_s * 100)  # 4 pair intervals of a VO up to 100 Hz

    def queue(self, frame: ScaleFrame) -> None:
        """A frame waits for its height; without range readings the oldest goes (bounded queue)."""
        self.frames.append(frame)
        if len(self.frames) > self.max_queued:
            del self.frames[0]

    def on_range(self, t_s: float, h_C: float | None, R_WV: Callable[[], np.ndarray], scale: ScaleEstimator,
                 on_pair: Callable[[ScalePair, float], None]) -> None:
        """A range reading at ``t_s`` with the camera height ``h_C`` (None: not valid). Queued
        frames between it and the last valid one get an interpolated height (or the filter's,
        by ``height_source``); each pair made goes to ``scale`` and then to ``on_pair``."""
        self._resolve(t_s, h_C, R_WV, scale, on_pair)
        self.last_range = (t_s, h_C)

    def _resolve(self, t_s: float, h_C: float | None, R_WV, scale, on_pair) -> None:
        if not self.frames or self.last_range is None:
            return
        t_prev, h_prev = self.last_range
        for fr in self.frames:
            if fr.h_C is None and t_prev <= fr.t_s <= t_s and h_prev is not None and h_C is not None:
                if self.cfg.height_source == "filter":
                    fr.h_C = fr.z_filter
                else:
                    a = (fr.t_s - t_prev) / (t_s - t_prev) if t_s > t_prev else 0.0
                    fr.h_C = (1 - a) * h_prev + a * h_C
        self._make_pairs(t_s, R_WV, scale, on_pair)

    def _drop_stale(self, frames: list[ScaleFrame], stale: float) -> bool | None:
        """True: the first frame was dropped (no height in time); False: wait; None: all known."""
        if not any(f.h_C is None for f in frames):
            return None
        if any(f.h_C is None and f.t_s < stale for f in frames):
            self.frames.pop(0)  # never got a valid height (dropout, spurious echo, out of reach)
            return True
        return False

    def _make_pairs(self, t_now: float, R_WV, scale: ScaleEstimator, on_pair) -> None:
        """Pairs ``pair_dt_s`` apart with heights at both ends. Each end is the mean of
        ``end_frames`` consecutive frames (VO position and height), which divides the VO's
        frame-to-frame jitter by sqrt(end_frames) without changing the baseline."""
        frames = self.frames
        k = max(1, self.cfg.end_frames)
        stale = t_now - self.STALE_S
        while len(frames) >= 2:
            waiting = self._drop_stale(frames[:k], stale)
            if waiting is not None:
                if waiting:
                    continue
                return
            j = next((i for i, f in enumerate(frames) if f.t_s - frames[0].t_s >= self.cfg.pair_dt_s - 1e-6), None)
            if j is None or len(frames) < j + k:
                return
            end = frames[j:j + k]
            waiting = self._drop_stale(end, stale)
            if waiting is not None:
                if waiting:
                    continue
                return
            start = frames[:k]
            dp = np.mean([f.p_VC for f in end], axis=0) - np.mean([f.p_VC for f in start], axis=0)
            dh = float(np.mean([f.h_C for f in end]) - np.mean([f.h_C for f in start]))
            z = float((R_WV() @ dp)[2])
            on_pair(scale.add(start[0].t_s, end[0].t_s, z, dh), t_now)
            del frames[:j]
