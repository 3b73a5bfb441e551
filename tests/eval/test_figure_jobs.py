"""figure_jobs: the jobs shared out by cost, drawn on forked processes as on this one, a failing
child's share drawn here."""

from __future__ import annotations

import os

import numpy as np
import pytest

from uavpose.eval import plots
from uavpose.eval.figure_jobs import FigureJob, default_workers, draw, draw_all, shares


class TestShares:
    def test_every_index_once_in_increasing_order(self):
        groups = shares([1, 5, 2, 2, 3, 1, 1], 3)
        assert sorted(i for g in groups for i in g) == list(range(7))
        assert all(g == sorted(g) for g in groups)

    def test_longest_first_to_the_least_loaded(self):
        costs = [3.5, 3, 3, 3, 7.2, 1, 3.5, 2.6]
        loads = [sum(costs[i] for i in g) for g in shares(costs, 2)]
        assert max(loads) - min(loads) <= max(costs) and abs(loads[0] - loads[1]) < 1.0

    def test_more_groups_than_jobs_leaves_some_empty(self):
        assert shares([1.0], 3) == [[0], [], []]


def job(seed: int, cost: float = 1.0) -> FigureJob:
    rng = np.random.default_rng(seed)
    return FigureJob(plots.series_figure, (np.arange(50.0), rng.normal(size=(50, 2)), ("a", "b"), "m"),
                     {"title": f"job {seed}"}, cost=cost)


def test_parallel_pngs_are_the_serial_ones_in_order():
    jobs = [job(k, cost=1 + k % 3) for k in range(5)]
    serial = [draw(j) for j in jobs]
    assert draw_all(jobs, workers=1) == serial
    assert draw_all(jobs, workers=3) == serial
    assert len(set(serial)) == len(serial)


def fails_in_a_child(parent: int, *args, **kw):
    """series_figure in the process ``parent``; an error in any other (a child)."""
    if os.getpid() != parent:
        raise RuntimeError("child failed")
    return plots.series_figure(*args, **kw)


def test_a_failed_child_share_is_drawn_here():
    jobs = [FigureJob(fails_in_a_child, (os.getpid(),) + j.args, j.kwargs, j.cost) for j in (job(0), job(1), job(2))]
    assert draw_all(jobs, workers=2) == [draw(j) for j in jobs]


def test_an_error_drawn_here_is_raised():
    def broken(*_):
        raise ValueError("bad figure")

    with pytest.raises(ValueError, match="bad figure"):
        draw_all([job(0), FigureJob(broken, cost=5.0)], workers=2)


def test_default_workers_is_between_one_and_the_cap():
    assert 1 <= default_workers() <= 4


@pytest.mark.parametrize("daemon", [False, True])
def test_a_process_with_another_thread_draws_alone_unless_a_daemon(daemon):
    import threading

    stop = threading.Event()
    other = threading.Thread(target=stop.wait, daemon=daemon)
    other.start()
    try:
        assert (default_workers() == 1) != daemon or os.cpu_count() == 1
    finally:
        stop.set()
        other.join()


def draw_in_a_pool_worker(seed: int) -> list[str]:
    return draw_all([job(seed), job(seed + 1)], workers=2)


def test_a_daemonic_pool_worker_draws_alone():
    import multiprocessing

    with multiprocessing.get_context("fork").Pool(1) as pool:
        assert pool.apply(draw_in_a_pool_worker, (0,)) == [draw(job(0)), draw(job(1))]
