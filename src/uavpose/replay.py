"""The scale phase again, OFFLINE (docs/design.md section 8, scale-phase replay): a second pass
of :func:`uavpose.pipeline.run_pipeline` with the scale then known replaces the output before the
VO's position was first fused; never the default nor the headline. And the scale in use at each
output time, which the run folder writes."""

from __future__ import annotations

import dataclasses

import numpy as np

from .config import Config
from .dataset import Dataset
from .pipeline import RunResult, run_pipeline

__all__ = ["replay_scale_phase", "scale_in_use"]


def scale_in_use(res: RunResult) -> tuple[np.ndarray, np.ndarray]:
    """The scale and its sigma the filter used at each output time (NaN before it was accepted),
    from the log of applied values (the current VO segment's)."""
    sc = res.scale
    lam = np.full(len(res.t_s), np.nan)
    sig = np.full(len(res.t_s), np.nan)
    if sc.value is None or sc.fusing_since_s is None:
        return lam, sig
    log = sc.log or ((sc.fusing_since_s, sc.value, sc.sigma),)
    times = np.array([t for t, _, _ in log])
    idx = np.searchsorted(times, res.t_s, side="right") - 1
    ok = (idx >= 0) & (res.t_s >= sc.fusing_since_s)
    lam[ok] = np.array([v for _, v, _ in log])[idx[ok]]
    sig[ok] = np.array([v for _, _, v in log])[idx[ok]]
    return lam, sig


def replay_scale_phase(ds: Dataset, cfg: Config, res: RunResult) -> tuple[RunResult, dict | None]:
    """The scale phase again with the VO poses it buffered, once the scale is known (docs/design.md 8).

    While the scale is collected no VO pose is fused and the INS with the range drifts (metres in
    ten seconds with a MEMS IMU). Offline, the poses buffered then are used: a second pass from
    the same alignment with ``fixed_vo_frame`` = (the scale accepted at ``fusing_since_s``, its
    ``T_WV``) gives the output before ``fusing_since_s``; from then on the first (causal) pass is
    kept, with its later re-estimates of the scale. Returns the mixed result and what was
    replayed (``mask``: the rows replaced), or ``res`` and None when nothing was. The counts,
    scale and innovations of the result are the causal pass's."""
    since = res.scale.fusing_since_s
    if since is None or res.anchor is None or res.anchor.segment != 0 or len(res.t_s) == 0:
        return res, None
    lam = scale_in_use(res)[0]
    lam_acc = float(lam[int(np.argmax(np.isfinite(lam)))])
    first = run_pipeline(ds, cfg, align_window=res.alignment.window,
                         fixed_vo_frame=(lam_acc, res.fusion_anchor.T_WV(lam_acc)))
    sel = res.t_s < since
    if len(first.t_s) != len(res.t_s) or not sel.any():
        return res, None
    mix = {name: np.where(sel.reshape((-1,) + (1,) * (getattr(res, name).ndim - 1)), getattr(first, name), getattr(res, name))
           for name in ("p_WB", "q_WB", "v_WB", "b_a", "b_g", "sigma", "imu_gap")}
    info = {"replayed": True, "rows": int(sel.sum()), "until_s": since, "scale": lam_acc, "mask": sel}
    return dataclasses.replace(res, **mix), info
