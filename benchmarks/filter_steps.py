"""IMU steps per second of the filter on this machine (a script, not a timed test).

Measures, within one run so the ratios mean something on a shared machine:
- the compiled batch prediction (mechanization + 15x15 covariance) in steps/s;
- the readable reference ``Eskf.predict`` in steps/s;
- one update alone in microseconds: the 6-dimensional anchored visual pose on the map demo's
  42-state filter and the 1-dimensional range height, by the compiled kernel, by
  ``Eskf.update`` (the kernel and its Python around it) and by the numpy reference, and the
  measurement models that feed it;
- the whole pipeline on the paper-outdoor simulation (alignment, scale, every update) in IMU
  samples per second of wall time, and its real-time factor; with the white VO model (the
  default), with the demo's "markov" one (23 augmented states) and with the map demo's (27: the
  along-track error a state too, on its own flight); each also with every update by the numpy
  reference (``reference_update``), in the same run;
- the start-up of a fresh process: imports, and the first compiled calls (numba's kernels are
  cached on disk: a second run compiles nothing, tests/filter/test_numba_cache.py);
- memory: the peak RSS of a long simulated flight (``--flight-s``, 600 s by default, 3600 for a
  whole hour) through the pipeline in a fresh process, per hour of flight, and what the result
  holds (the pipeline keeps every output state in memory: one row per IMU sample); and the same
  flight, read from disk, through the streaming estimator (``uavpose.online``, as a live run: each
  output sent on), its peak RSS and its growth per hour.
Pinned to one core when the OS allows it (run: ``python benchmarks/filter_steps.py``).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

from timing import best_of  # benchmarks/timing.py, beside this script
from uavpose.app.demo import DemoConfig, map_demo_config
from uavpose.filter import update as kf_update
from uavpose.filter.eskf import Eskf, NominalState
from uavpose.models.range_height import range_height_model
from uavpose.pipeline import run_estimator, run_pipeline
from uavpose.sim.scenarios import default_config, simulate


def _filter() -> Eskf:
    x0 = NominalState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3))
    return Eskf(x0, np.eye(15) * 1e-4, 0.0, np.zeros(3), np.array([0.0, 0.0, 9.81]))


def per_call_us(fn, n: int) -> float:
    """Microseconds per call, the best of 5 loops of ``n`` calls."""
    return 1e6 * best_of(lambda: [fn() for _ in range(n)], 5) / n


def prediction() -> None:
    rng = np.random.default_rng(0)
    n = 200_000
    t = 0.005 * np.arange(1, n + 1)
    w = rng.normal(0.0, 0.3, (n, 3))
    f = rng.normal(0.0, 0.5, (n, 3)) + [0.0, 0.0, 9.81]
    _filter().predict_batch(t[:10], w[:10], f[:10])  # compile / load the numba cache
    batch = best_of(lambda: _filter().predict_batch(t, w, f), 3)
    m = 5_000

    def ref() -> None:
        kf = _filter()
        for k in range(m):
            kf.predict(t[k], w[k], f[k])

    reference = best_of(ref, 3)
    print(f"batch prediction (numba):  {n / batch:12,.0f} IMU steps/s")
    print(f"reference Eskf.predict:     {m / reference:12,.0f} IMU steps/s  (batch is {n / batch / (m / reference):.0f}x)")


def _timed_update(kf: Eskf, model: tuple, reference: bool) -> float:
    """``Eskf.update`` in microseconds, the state put back after each (the update's own cost)."""
    x, P, aug_x = kf.x, kf.P, dict(kf.aug_x)
    kf.reference_update = reference

    def one() -> None:
        kf.update(*model, kind="bench", gate=False)
        kf.x, kf.P, kf.aug_x = x, P, dict(aug_x)
        kf.innovations.pop()

    us = per_call_us(one, 300)
    kf.reference_update = False
    return us


def update_alone() -> None:
    cfg = map_demo_config()
    ds = simulate("paper-outdoor", 0, cfg.sim)
    _, est = run_estimator(ds, cfg.estimator)
    kf, errors = est.kf, est.vision.errors
    p_VC, R_VC = ds.vo.p_VC[-1], est.vision.first.R_VC
    vo = lambda: errors.measurement(kf, p_VC, R_VC, est.vision.first.p_VC)  # noqa: E731
    rh = lambda: range_height_model(kf.x, 5.0, ds.calib.T_BR, est.range.ground_z_m, 0.05)  # noqa: E731
    n = kf.P.shape[0]
    print(f"one update on the map demo's {n}-state filter, microseconds per call:")
    for name, model_fn in (("visual pose (6-dim)", vo), ("range height (1-dim)", rh)):
        r, H, R = model_fn()
        r, H, R = np.atleast_1d(np.asarray(r, float)), np.ascontiguousarray(H, float), np.ascontiguousarray(R, float)
        rot = kf.rotation_starts()
        kernel = per_call_us(lambda: kf_update.joseph_update(kf.P, r, H, R, np.inf, rot), 1000)
        ref = per_call_us(lambda: kf_update.joseph_update_reference(kf.P, r, H, R, np.inf, rot), 300)
        print(f"  {name:22s} kernel {kernel:7.1f}, Eskf.update {_timed_update(kf, (r, H, R), False):7.1f} "
              f"(numpy reference {_timed_update(kf, (r, H, R), True):7.1f}, its routine alone {ref:7.1f}); "
              f"the model {per_call_us(model_fn, 300):7.1f}")


def whole_pipeline() -> None:
    ds = simulate("paper-outdoor", 0)
    dur = ds.imu.t_s[-1] - ds.imu.t_s[0]
    print(f"whole pipeline, paper-outdoor ({len(ds.imu)} IMU samples, {len(ds.vo)} VO, {len(ds.range)} range, "
          f"{len(ds.mag)} mag, {dur:.0f} s), IMU samples/s (real-time factor); with the numpy reference update:")
    map_cfg = map_demo_config()
    ds_map = simulate("paper-outdoor", 0, map_cfg.sim)
    runs = (("white VO model (15 states)", ds, None), ("markov, the demo's filter (38 states)", ds, DemoConfig().estimator),
            ("the map demo's filter (42 states)", ds_map, map_cfg.estimator))
    for name, d, cfg in runs:
        out = []
        for reference in (False, True):
            run_pipeline(d, cfg, reference_update=reference)  # warm
            out.append(best_of(lambda: run_pipeline(d, cfg, reference_update=reference), 3))
        print(f"  {name:38s} {len(d.imu) / out[0]:9,.0f}/s ({dur / out[0]:4.0f}x); reference {len(d.imu) / out[1]:9,.0f}/s "
              f"({dur / out[1]:4.0f}x): {out[1] / out[0]:.2f}x the time")


def _nbytes(obj) -> int:
    """The bytes of the arrays in ``obj`` (a RunResult field), recursively, plus ~100 per object."""
    if isinstance(obj, np.ndarray):
        return obj.nbytes + 112
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return sum(_nbytes(getattr(obj, f.name)) for f in dataclasses.fields(obj)) + 100
    if isinstance(obj, dict):
        return sum(_nbytes(v) for v in obj.values()) + 100
    if isinstance(obj, (tuple, list)):
        return sum(_nbytes(v) for v in obj) + 8 * len(obj) + 56
    return 32


def _rss_mb(field: str) -> float:
    """``VmRSS`` (now) or ``VmHWM`` (the peak) of this process [MB], from /proc (Linux); else the peak."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field + ":"):
                    return float(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _reset_peak_rss() -> None:
    """Linux: the peak RSS set back to the current one (``echo 5 > /proc/self/clear_refs``)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def memory_child(flight_s: float) -> None:
    """In a fresh process: simulate ``flight_s`` of paper-outdoor flight, run the pipeline, print
    the peak RSS before and after and the result's parts (read by :func:`memory`)."""
    logging.disable(logging.WARNING)
    run_pipeline(simulate("paper-outdoor", 0))  # numba's code loaded and the caches warm: not per flight
    cfg = default_config("paper-outdoor")
    cfg = dataclasses.replace(cfg, trajectory=dataclasses.replace(cfg.trajectory, duration_s=flight_s))
    ds = simulate("paper-outdoor", 0, cfg)
    before = _rss_mb("VmRSS")
    _reset_peak_rss()  # the simulation's own peak is not the pipeline's
    t0 = time.perf_counter()
    res = run_pipeline(ds)
    wall = time.perf_counter() - t0
    peak = _rss_mb("VmHWM")
    parts = {f.name: _nbytes(getattr(res, f.name)) / 2**20 for f in dataclasses.fields(res)}
    data = sum(_nbytes(getattr(ds, f.name)) for f in dataclasses.fields(ds)) / 2**20
    print(before, peak, wall, len(ds.imu), data, repr(parts))


def memory(flight_s: float) -> None:
    out = subprocess.run([sys.executable, __file__, "--memory-child", str(flight_s)], capture_output=True, text=True,
                         check=True).stdout.split(maxsplit=5)
    before, peak, wall, n_imu, data = (float(v) for v in out[:5])
    parts = eval(out[5])  # noqa: S307 (our own child's repr of a dict of floats)
    big = sorted(parts.items(), key=lambda kv: -kv[1])[:4]
    per_h = 3600.0 / flight_s
    print(f"memory, a {flight_s:.0f} s simulated flight ({n_imu:,.0f} IMU samples; {n_imu / wall:,.0f}/s) in a fresh process:")
    print(f"  peak RSS {peak:.0f} MB, {before:.0f} MB of it before the pipeline (the simulated data: {data:.0f} MB of "
          f"arrays); the pipeline adds {peak - before:.0f} MB: {(peak - before) * per_h:.0f} MB per hour of flight, "
          f"the data {data * per_h:.0f} MB per hour")
    print("  the result holds, MB: " + ", ".join(f"{k} {v:.1f}" for k, v in big)
          + f" (of {sum(parts.values()):.0f}; every output row is kept: states, sigma, the INS-alone twin)")


def streaming_memory_child(path: str) -> None:
    """In a fresh process: the recording pickled at ``path`` (no truth: a live run has none) through
    the streaming estimator, every IMU sample's output taken and dropped (as a live run sends it
    on); prints the RSS before the run and its peak, the RSS half-way and at the end (read by
    :func:`streaming_memory`). Nothing runs before it: numba's cached code loads on first use."""
    from uavpose.online import arrival_order, start_online
    from uavpose.online.feed import push_sample

    logging.disable(logging.WARNING)
    with open(path, "rb") as f:
        ds = pickle.load(f)
    before = _rss_mb("VmRSS")
    _reset_peak_rss()
    t0 = time.perf_counter()
    online = start_online(ds)
    _, code, row = arrival_order(ds, online.t_s)
    half, rss_half, n_out = len(code) // 2, 0.0, 0
    for j, (c, i) in enumerate(zip(code.tolist(), row.tolist())):
        n_out += push_sample(online, ds, c, i) is not None  # the output dropped: sent on, in a live run
        if j == half:
            rss_half = _rss_mb("VmRSS")
    online.finish()
    print(before, _rss_mb("VmHWM"), time.perf_counter() - t0, n_out, rss_half, _rss_mb("VmRSS"))


def streaming_memory(flight_s: float) -> None:
    """The streaming estimator's memory over a ``flight_s`` simulated flight, in a fresh process
    that reads the recording from disk (simulated here first)."""
    cfg = default_config("paper-outdoor")
    ds = simulate("paper-outdoor", 0, dataclasses.replace(cfg, trajectory=dataclasses.replace(cfg.trajectory,
                                                                                               duration_s=flight_s)))
    data = sum(_nbytes(getattr(ds, f.name)) for f in dataclasses.fields(ds) if f.name != "truth") / 2**20
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "recording.pickle")
        with open(path, "wb") as f:
            pickle.dump(dataclasses.replace(ds, truth=None), f)
        del ds
        out = subprocess.run([sys.executable, __file__, "--streaming-memory-child", path], capture_output=True,
                             text=True, check=True).stdout.split()
    before, peak, wall, n_out, rss_half, rss_end = (float(v) for v in out[:6])
    per_h = 3600.0 / flight_s
    print(f"memory, streaming (uavpose.online; each output sent on, not kept), a {flight_s:.0f} s flight read from disk "
          f"({n_out:,.0f} outputs, {n_out / wall:,.0f}/s) in a fresh process: peak RSS {peak:.0f} MB; {before:.0f} MB "
          f"before the run (imports and the recording's {data:.0f} MB of arrays); the run adds {peak - before:.0f} MB "
          f"at its peak (numba's code loaded on first use included); over the second half the RSS changed by "
          f"{rss_end - rss_half:+.0f} MB: {(rss_end - rss_half) * 2 * per_h:+.0f} MB per hour of flight")


STARTUP = """
import time
t0 = time.perf_counter()
import numpy as np
from uavpose.filter.eskf import Eskf, NominalState
from uavpose.models.visual_pose import visual_pose_model_compiled
t1 = time.perf_counter()
x0 = NominalState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3))
kf = Eskf(x0, np.eye(15) * 1e-4, 0.0, np.zeros(3), np.array([0.0, 0.0, 9.81]))
kf.predict_batch(np.array([0.005, 0.01]), np.zeros((2, 3)), np.tile([0.0, 0.0, 9.81], (2, 1)))
kf.update(*visual_pose_model_compiled(kf.x, np.zeros(3), np.eye(3), np.eye(4), 0.01, 0.01), kind="vo")
print(t1 - t0, time.perf_counter() - t1)
"""


def startup() -> None:
    """A fresh process twice: the first kernels' calls (numba's disk cache loaded, or compiled)."""
    runs = [subprocess.run([sys.executable, "-c", STARTUP], capture_output=True, text=True, check=True).stdout.split()
            for _ in range(2)]
    print("start-up of a fresh process (the second: every kernel from numba's disk cache): "
          + "; ".join(f"imports {float(a):.2f} s, first prediction and update {float(b):.2f} s" for a, b in runs))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flight-s", type=float, default=600.0, help="the memory run's flight [s] (3600: a whole hour)")
    ap.add_argument("--memory-child", type=float, help=argparse.SUPPRESS)
    ap.add_argument("--streaming-memory-child", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    if args.memory_child:
        memory_child(args.memory_child)
        return
    if args.streaming_memory_child:
        streaming_memory_child(args.streaming_memory_child)
        return
    logging.disable(logging.WARNING)
    startup()
    prediction()
    update_alone()
    whole_pipeline()
    memory(args.flight_s)
    streaming_memory(args.flight_s)


if __name__ == "__main__":
    main()
