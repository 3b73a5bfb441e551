"""The whole suite's collection hook: the tests that share a costly module fixture run on one
xdist worker.

pytest-xdist sends each test to whichever worker is free, so a module fixture used by several tests
is built again by every worker that gets one of them. With ``--dist loadgroup`` (``addopts`` in
pyproject.toml) the tests of one ``xdist_group`` run on one worker: here each test that uses a
fixture of :data:`COSTLY` is grouped by its file and that fixture, unless it names a group itself
(``@pytest.mark.xdist_group``, as tests/app/test_demo.py does). Every other test is distributed
one by one: grouping tests around a cheap fixture would only run long tests one after another.
"""

from __future__ import annotations

import pytest

# Module fixtures of tens of seconds or more, each used by several tests.
COSTLY = {
    "runs",  # tests/online/test_online_euroc.py: V1_01 on time and streamed with the VO late
    "pool_batch",  # tests/app/test_batch.py: a batch interrupted and resumed on the process pool
    "lossy_10x",  # tests/app/test_live_e2e.py: live and replay-mavlink at 10x with losses
    "takeoff_vo",  # tests/sim/test_frontend_loop.py: the front end over 100 rendered frames
    "compared",  # tests/app/test_px4_reference_data.py: a PX4 log run and its reference exported
    "report_html",  # tests/eval/test_report_browser.py: a run folder and its report drawn
    "finished_demo",  # tests/test_cli_output_safety.py: a complete demo folder, the earlier result
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        shared = sorted(COSTLY & set(getattr(item, "fixturenames", ())))
        if shared:
            item.add_marker(pytest.mark.xdist_group(f"{item.path.name}:{shared[0]}"))
