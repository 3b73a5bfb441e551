"""IMU steps per second of the filter on this machine (a script, not a timed test).

Measures, within one run so the ratios mean something on a shared machine:
- the compiled batch prediction (mechanization + 15x15 covariance) in steps/s;
- the readable reference ``Eskf.predict`` in steps/s;
- the whole pipeline on the paper-outdoor simulation (alignment, scale, every update) in IMU
  samples per second of wall time, and its real-time factor; with the white VO model (the
  default), with the demo's "markov" one (23 augmented states) and with the map demo's (27: the
  along-track error a state too, on its own flight).
Pinned to one core with ``taskset -c 0`` when available (run: ``python benchmarks/filter_steps.py``).
"""

from __future__ import annotations

import os
import time

import numpy as np

from uavpose.filter.eskf import Eskf, NominalState
from uavpose.app.demo import DemoConfig, map_demo_config
from uavpose.pipeline import run_pipeline
from uavpose.sim.scenarios import simulate


def _filter() -> Eskf:
    x0 = NominalState(np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3), np.zeros(3), np.zeros(3))
    return Eskf(x0, np.eye(15) * 1e-4, 0.0, np.zeros(3), np.array([0.0, 0.0, 9.81]))


def best_of(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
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
    ds = simulate("paper-outdoor", 0)
    run_pipeline(ds)  # warm
    whole = best_of(lambda: run_pipeline(ds), 3)
    dur = ds.imu.t_s[-1] - ds.imu.t_s[0]
    print(f"batch prediction (numba):  {n / batch:12,.0f} IMU steps/s")
    print(f"reference Eskf.predict:     {m / reference:12,.0f} IMU steps/s  (batch is {n / batch / (m / reference):.0f}x)")
    print(f"whole pipeline, paper-outdoor ({len(ds.imu)} IMU samples, {len(ds.vo)} VO, {len(ds.range)} range, {len(ds.mag)} mag):")
    print(f"                            {len(ds.imu) / whole:12,.0f} IMU samples/s, {whole:.2f} s for {dur:.0f} s of data ({dur / whole:.0f}x real time)")
    markov = DemoConfig().estimator  # the demo's filter: 15 + 23 augmented states
    run_pipeline(ds, markov)
    whole_m = best_of(lambda: run_pipeline(ds, markov), 3)
    print("the same with vision.vo_error_model 'markov' (38 states once fusing, the demo's filter):")
    print(f"                            {len(ds.imu) / whole_m:12,.0f} IMU samples/s, {whole_m:.2f} s ({dur / whole_m:.0f}x real time)")
    cfg = map_demo_config()
    ds_map = simulate("paper-outdoor", 0, cfg.sim)
    run_pipeline(ds_map, cfg.estimator)
    whole_map = best_of(lambda: run_pipeline(ds_map, cfg.estimator), 3)
    print("the map demo's filter (--slow-error map: 42 states once fusing):")
    print(f"                            {len(ds_map.imu) / whole_map:12,.0f} IMU samples/s, {whole_map:.2f} s "
          f"({dur / whole_map:.0f}x real time; {whole_map / whole_m:.2f} of the markov run's time)")


if __name__ == "__main__":
    main()
