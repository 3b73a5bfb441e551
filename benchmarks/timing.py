"""The benchmarks' shared timing helper (a script's own folder is on sys.path when it runs)."""

from __future__ import annotations

import time


def best_of(fn, repeats: int = 5) -> float:
    """The fastest of ``repeats`` calls of ``fn`` [s]: the least disturbed by other load."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)
