"""The cost of the streaming estimator's buffer (a script, not a timed test).

Measures, within one run so the ratios mean something on a shared machine, IMU samples per second
of wall time through :class:`uavpose.online.OnlineEstimator` (every IMU sample pushed and its
output returned, every measurement pushed in arrival order, :func:`uavpose.online.feed`):

- the batch pipeline (:func:`uavpose.pipeline.run_pipeline`) for reference;
- the streaming estimator with every stream on time (zero latency: no rewind);
- the VO delivered 100 ms after its stamps (every pose rewinds past the range readings since);
- the VO 100 ms late and shuffled within 200 ms (the V1_01 test's set-up);

and the checkpoint: one generic copy of the estimator at the end of the run against
``copy.deepcopy``, and the run with 100 ms VO latency for a few checkpoint periods (what
``filter.checkpoint_period_s`` was chosen on). The flight: the simulated short flight (seed 0,
white VO model), or ``--markov`` with the VO's error as states.
Run: ``python benchmarks/online_buffer.py [--markov] [--periods 0.05 0.2 0.5]``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import logging

from timing import best_of  # benchmarks/timing.py, beside this script
from uavpose.config import Config
from uavpose.online import Delay, feed, start_online
from uavpose.online.checkpoint import Snapshots
from uavpose.pipeline import run_pipeline
from uavpose.sim.scenarios import simulate


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markov", action="store_true", help="vision.vo_error_model markov")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--periods", type=float, nargs="*", default=[0.05, 0.1, 0.2, 0.5])
    args = ap.parse_args()
    logging.disable(logging.WARNING)
    ds = simulate("short-flight", 0)
    cfg = Config()
    if args.markov:
        cfg = dataclasses.replace(cfg, vision=dataclasses.replace(cfg.vision, vo_error_model="markov"))
    n = len(run_pipeline(ds, cfg).t_s)  # also compiles the kernels
    cases = {
        "batch pipeline (reference)": lambda: run_pipeline(ds, cfg),
        "streaming, on time": lambda: feed(start_online(ds, cfg), ds),
        "streaming, VO 100 ms late": lambda: feed(start_online(ds, cfg), ds, {"vo": Delay(0.1)}),
        "streaming, VO 100 ms late, shuffled in 200 ms": lambda: feed(start_online(ds, cfg), ds, {"vo": Delay(0.1, 0.0, 0.2)}),
    }
    print(f"short flight, {n} IMU samples after alignment, vo_error_model {cfg.vision.vo_error_model}, "
          f"checkpoint_period_s {cfg.filter.checkpoint_period_s}, horizon {cfg.filter.delay_horizon_s} s")
    rate = {}
    for name, fn in cases.items():
        rate[name] = n / best_of(fn, args.repeats)
        print(f"  {name:48s} {rate[name]:9.0f} IMU samples/s")
    on_time = rate["streaming, on time"]
    print(f"  ratio VO 100 ms late / on time: {rate['streaming, VO 100 ms late'] / on_time:.2f}; "
          f"shuffled / on time: {rate['streaming, VO 100 ms late, shuffled in 200 ms'] / on_time:.2f}; "
          f"on time / batch: {on_time / rate['batch pipeline (reference)']:.2f}")
    on = start_online(ds, cfg)
    feed(on, ds)
    est, snaps = on.estimator, Snapshots()
    t_snap = best_of(lambda: [snaps.copy(est) for _ in range(50)], 3) / 50
    t_deep = best_of(lambda: copy.deepcopy(est), 3)
    print(f"checkpoint of the estimator at the end ({len(est.kf.innovations)} innovation records): "
          f"{t_snap * 1e3:.2f} ms; copy.deepcopy {t_deep * 1e3:.1f} ms")
    for period in args.periods:
        c = dataclasses.replace(cfg, filter=dataclasses.replace(cfg.filter, checkpoint_period_s=period))
        for name, delays in (("on time", None), ("VO 100 ms late", {"vo": Delay(0.1)})):
            r = n / best_of(lambda: feed(start_online(ds, c), ds, delays), 1)
            print(f"  checkpoint_period_s {period:5.2f}, {name:15s} {r:9.0f} IMU samples/s")


if __name__ == "__main__":
    main()
