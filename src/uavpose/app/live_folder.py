"""The run folder of a live session (docs/design.md section 15.3): written at the end, complete and
atomically, exactly as ``uavpose run`` writes its folder (:func:`uavpose.app.run_folder.write_run_folder`
inside :func:`uavpose.io.output_folder.output_folder`), from the samples the session's estimator
took, run through the pipeline causally (no scale-phase replay: the session had none). With every
measurement inside the output's lag this is the session's own fused trajectory. Beside the usual
files: ``messages.tlog`` (the message log) and ``attitude_reference.tum`` (the autopilot's ATTITUDE,
never fused), and ``summary.json`` gains a ``live`` block.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..io.output_folder import output_folder
from ..io.trajectory import Trajectory, write_tum
from ..pipeline import run_pipeline
from .declination import resolve_declination, yaw_reference
from .live import LiveRun, latency_stats
from .run_folder import RunFiles, write_run_folder
from .summary import run_summary


def live_summary(run: LiveRun) -> dict:
    """The ``live`` block: links, what the session ignored, the estimator's counts, time, output, cost."""
    s = run.session
    counts = s.online.counts if s.online is not None else None
    imu_t = [x[0] for x in s.buf.imu]
    flight_s = float(imu_t[-1] - imu_t[0]) if len(imu_t) > 1 else 0.0
    off, src = run.clock.offset(run.clock.mins[-1][0] if run.clock.mins else 0.0)
    return {
        "links": {k: f.counts.as_dict() for k, f in run.links.items()},
        "ignored": {**s.counts, "imu_other_source": run.imu_other_source},
        "estimator_counts": {k: vars(c).copy() for k, c in counts.items()} if counts is not None else None,
        "phase_at_end": s.phase, "reset_counter": s.reset_counter, "stalls": run.stalls,
        "output": {"sent": run.odometry_sent, "rate_hz": s.opt.rate_hz, "now": s.opt.now, "lag_s": s.opt.lag_s},
        "latency_imu_to_output": latency_stats(run.latency_s),
        "clock": {"offset_s": off, "source": src, "timesync_answers": run.timesync_answers},
        "stream_requests": run.stream_requests,
        "cpu_s": run.cpu_s, "wall_s": run.wall_s, "flight_s": flight_s,
        "cpu_per_flight_s": run.cpu_s / flight_s if flight_s > 0 else None,
        "message_log": str(run.log_path),
    }


def write_live_folder(out: str | Path, run: LiveRun, sources: dict, overwrite: bool = False) -> dict:
    """The run folder of ``run`` into ``out``; returns its summary. An ``InputError`` when the
    session never aligned (there is no state to write; the message log stays)."""
    s = run.session
    if s.online is None:
        raise InputError(f"the session ended before the alignment ({s.phase}): no run folder written; "
                         f"the message log is {run.log_path}")
    ds = s.dataset()
    res = run_pipeline(ds, s.cfg, align_window=s.window)
    summary = run_summary(ds, res, s.cfg, sources, s.imu_source or "filter defaults", s.range_axis, None)
    summary["yaw_reference"] = yaw_reference(resolve_declination(ds, "", None), res.alignment.used_magnetometer)
    summary["replay"] = {"replayed": False}
    summary["live"] = live_summary(run)
    files = RunFiles(config=s.cfg, summary=summary)
    with output_folder(out, (), overwrite) as tmp:
        write_run_folder(tmp, res, ds.t0_ns, files)
        if run.log_path.is_file():
            shutil.copyfile(run.log_path, tmp / "messages.tlog")
        att = s.buf.attitude
        if att:
            t = np.array([a[0] for a in att])
            write_tum(Trajectory(t, np.zeros((len(t), 3)), np.array([a[1] for a in att]), 0), tmp / "attitude_reference.tum")
    return summary


__all__ = ["live_summary", "write_live_folder"]
