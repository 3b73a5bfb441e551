"""The compiled kernels are cached on disk (numba ``cache=True``): a second process that runs the
pipeline compiles nothing, it loads every kernel from the cache."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"

CHILD = """
import json, logging
logging.disable(logging.WARNING)
from numba.core.registry import CPUDispatcher
from uavpose.app.demo import DemoConfig
from uavpose.pipeline import run_pipeline
from uavpose.sim.scenarios import simulate
from uavpose.filter import augmented_kernel, kernel, kernel_so3, update
from uavpose.models import visual_pose, visual_pose_anchored
ds = simulate("paper-outdoor", 0)
run_pipeline(ds)
run_pipeline(ds, DemoConfig().estimator)
out = {}
for mod in (augmented_kernel, kernel, kernel_so3, update, visual_pose, visual_pose_anchored):
    for name, f in vars(mod).items():
        if isinstance(f, CPUDispatcher) and f.signatures:
            st = f.stats
            out[mod.__name__ + "." + name] = [sum(st.cache_hits.values()), sum(st.cache_misses.values())]
print(json.dumps(out))
"""


def _run_child() -> dict[str, list[int]]:
    env = {"PYTHONPATH": str(SRC), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_a_second_process_compiles_nothing() -> None:
    _run_child()  # fills the cache if it is not yet
    stats = _run_child()
    assert len(stats) >= 10  # the pipeline ran the compiled kernels
    compiled = {name: misses for name, (hits, misses) in stats.items() if misses}
    assert compiled == {}, f"compiled again in a second process: {compiled}"
    assert all(hits > 0 for hits, _ in stats.values())
