"""Shared by the streaming estimator's tests: a short simulated flight, cut to keep them quick."""

from __future__ import annotations

import dataclasses

import numpy as np

from uavpose.config import Config
from uavpose.dataset import Dataset
from uavpose.sim.scenarios import simulate


def short_flight(t_end_s: float = 16.0, seed: int = 0) -> Dataset:
    """The short flight up to ``t_end_s``: the alignment, the scale phase and a few seconds of fusion."""
    ds = simulate("short-flight", seed)

    def cut(stream):
        keep = stream.t_s <= t_end_s
        fields = {f.name: getattr(stream, f.name) for f in dataclasses.fields(stream)}
        return type(stream)(**{k: (v[keep] if isinstance(v, np.ndarray) and v.shape[:1] == keep.shape else v)
                               for k, v in fields.items()})

    return dataclasses.replace(ds, imu=cut(ds.imu), range=cut(ds.range), vo=cut(ds.vo), mag=cut(ds.mag),
                               truth=cut(ds.truth))


def config(vo_error_model: str = "white") -> Config:
    cfg = Config()
    return dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, vo_error_model=vo_error_model))
