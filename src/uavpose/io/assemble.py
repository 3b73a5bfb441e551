"""Streams in int64 nanoseconds -> one :class:`~uavpose.dataset.Dataset` (docs/design.md sections 2, 9).

Every reader collects its streams with file stamps (int64 ns) in :class:`NsStreams` and calls
:func:`build_dataset`, which picks the epoch ``t0_ns`` (the earliest first stamp of any stream,
truth and images included) and converts to float64 seconds since it. :func:`to_ns` is the inverse
used by the writers: ``t0_ns + round(t_s * 1e9)``, exact to 1 ns for recordings of days.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..dataset import (Calibration, Dataset, ImageStream, ImuStream, MagStream, RangeStream, Truth,
                       VoStream)
from ..errors import InputError

log = logging.getLogger(__name__)


@dataclass
class NsStreams:
    """Raw streams on the file clock. Each entry maps field names to arrays; ``t_ns`` is int64."""

    imu: dict[str, np.ndarray] | None = None  # t_ns, gyro_rad_s (N,3), acc_m_s2 (N,3)
    mag: dict[str, np.ndarray] | None = None  # t_ns, field_B (N,3) [uT]
    range: dict[str, np.ndarray] | None = None  # t_ns, range_m (N,)
    vo: dict[str, np.ndarray] | None = None  # t_ns, p_VC, q_VC (wxyz), segment?, t_arrival_ns?
    images: dict[str, Any] | None = None  # t_ns, paths (tuple[str]) or frames (list[ndarray])
    truth: dict[str, np.ndarray] | None = None  # t_ns, p_WB, q_WB (wxyz), v_WB?, b_a?, b_g?
    reports: dict[str, dict] = field(default_factory=dict)

    def first_stamps(self) -> list[int]:
        out = []
        for s in (self.imu, self.mag, self.range, self.vo, self.images, self.truth):
            if s is not None and len(s["t_ns"]):
                out.append(int(s["t_ns"][0]))
        return out


def to_seconds(t_ns: np.ndarray, t0_ns: int) -> np.ndarray:
    """Float64 seconds since ``t0_ns`` of int64 stamps (the subtraction is exact in int64)."""
    return (np.asarray(t_ns, dtype=np.int64) - np.int64(t0_ns)).astype(np.float64) * 1e-9


def to_ns(t_s: np.ndarray, t0_ns: int) -> np.ndarray:
    """Int64 stamps of float64 seconds since ``t0_ns``, rounded to the nearest ns."""
    return np.int64(t0_ns) + np.round(np.asarray(t_s, dtype=np.float64) * 1e9).astype(np.int64)


def empty_imu() -> dict[str, np.ndarray]:
    return {"t_ns": np.zeros(0, np.int64), "gyro_rad_s": np.zeros((0, 3)), "acc_m_s2": np.zeros((0, 3))}


def build_dataset(s: NsStreams, calib: Calibration, name: str, meta: dict[str, Any] | None = None,
                  t0_ns: int | None = None, source: str = "") -> Dataset:
    """The :class:`Dataset` of ``s``; ``t0_ns`` defaults to the earliest first stamp."""
    if s.imu is None:
        raise InputError(f"{source}: no IMU stream")
    firsts = s.first_stamps()
    t0 = int(t0_ns if t0_ns is not None else (min(firsts) if firsts else 0))
    meta = dict(meta or {})
    meta["read_report"] = dict(s.reports)
    try:
        imu = ImuStream(to_seconds(s.imu["t_ns"], t0), s.imu["gyro_rad_s"], s.imu["acc_m_s2"])
        mag = None if s.mag is None else MagStream(to_seconds(s.mag["t_ns"], t0), s.mag["field_B"], "uT")
        rng = None if s.range is None else RangeStream(to_seconds(s.range["t_ns"], t0), s.range["range_m"])
        vo = None
        if s.vo is not None:
            arr = s.vo.get("t_arrival_ns")
            vo = VoStream(to_seconds(s.vo["t_ns"], t0), s.vo["p_VC"], s.vo["q_VC"], s.vo.get("segment"),
                          None if arr is None else to_seconds(arr, t0))
        images = None
        if s.images is not None:
            images = ImageStream(to_seconds(s.images["t_ns"], t0), s.images.get("paths"),
                                 s.images.get("frames"))
        truth = None
        if s.truth is not None:
            tr = s.truth
            truth = Truth(to_seconds(tr["t_ns"], t0), tr["p_WB"], tr["q_WB"], tr.get("v_WB"),
                          tr.get("b_a"), tr.get("b_g"))
    except InputError as e:
        raise InputError(f"{source}: {e}") from e
    return Dataset(imu=imu, calib=calib, mag=mag, range=rng, vo=vo, images=images, truth=truth,
                   name=name, t0_ns=t0, meta=meta)


def dataset_to_ns(ds: Dataset) -> NsStreams:
    """The streams of ``ds`` back on the file clock (the writers' view)."""
    t0 = ds.t0_ns
    s = NsStreams()
    s.imu = {"t_ns": to_ns(ds.imu.t_s, t0), "gyro_rad_s": ds.imu.gyro_rad_s, "acc_m_s2": ds.imu.acc_m_s2}
    if ds.mag is not None:
        s.mag = {"t_ns": to_ns(ds.mag.t_s, t0), "field_B": ds.mag.field_B}
    if ds.range is not None:
        s.range = {"t_ns": to_ns(ds.range.t_s, t0), "range_m": ds.range.range_m}
    if ds.vo is not None:
        s.vo = {"t_ns": to_ns(ds.vo.t_s, t0), "p_VC": ds.vo.p_VC, "q_VC": ds.vo.q_VC, "segment": ds.vo.segment}
        if ds.vo.t_arrival_s is not None:
            s.vo["t_arrival_ns"] = to_ns(ds.vo.t_arrival_s, t0)
    if ds.images is not None:
        s.images = {"t_ns": to_ns(ds.images.t_s, t0), "paths": ds.images.paths, "frames": ds.images.frames}
    if ds.truth is not None:
        tr = ds.truth
        s.truth = {"t_ns": to_ns(tr.t_s, t0), "p_WB": tr.p_WB, "q_WB": tr.q_WB, "v_WB": tr.v_WB,
                   "b_a": tr.b_a, "b_g": tr.b_g}
    return s


def simulated_streams(meta: dict[str, Any], present: list[str]) -> set[str]:
    """Stream names marked simulated by ``meta["simulated"]`` (True, or a collection of names)."""
    sim = meta.get("simulated", False)
    if sim is True:
        return set(present)
    if not sim:
        return set()
    if isinstance(sim, str):
        return {sim} & set(present)
    return set(sim) & set(present)


def read_optional(source: Any, topic: str, role: str, read: Callable[[], None], skipped: dict[str, str]) -> bool:
    """``read()`` one optional stream (a bag's or a ULog's topic); when it raises :class:`InputError`
    the topic is skipped with one warning naming it and why (``skipped[topic]``), and False is
    returned: the run goes on without it."""
    try:
        read()
    except InputError as e:
        why = str(e).split(f" topic {topic}: ", 1)[-1].split(f"{source}: ", 1)[-1]
        log.warning("%s: topic %s (%s) skipped, the run goes on without it: %s", source, topic, role, why)
        skipped[topic] = f"{role}: {why}"
        return False
    return True
