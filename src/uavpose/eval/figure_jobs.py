"""The report's figures as jobs, drawn on several processes at once (fork) or one after another.

A :class:`FigureJob` holds a figure function of ``plots.py`` and its arguments; :func:`draw_all`
turns a list of them into base64 PNGs, in order. With ``workers`` > 1 (and fork available) the jobs
are shared out by their ``cost`` (longest first, each to the least loaded process); this process
draws one share and each forked child (``multiprocessing``, start method "fork") another, which
it sends back through a pipe as text (base64 holds no newline). The children inherit the arrays,
so nothing is pickled. A child that fails (an exception, a signal) leaves its share to be drawn
here, where the same error then shows.
Each figure is drawn alone and deterministically: the PNGs are those of the serial path.

Measured on the demo's run (seed 0, 12 figures, 2.15 s on one process): about 1.2 s on two when
both cores are free; no gain, and about 0.05 s lost to the fork, when another process holds one.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess
from typing import Any

from . import plots

MAX_WORKERS = 4  # the report has about a dozen figures: more processes than this gain nothing


@dataclass(frozen=True)
class FigureJob:
    """One figure: ``figure(*args, **kwargs)`` returns a matplotlib Figure; ``cost`` is its
    relative drawing time (about 0.05 s per panel here), used only to share out the jobs."""

    figure: Callable[..., Any]
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    cost: float = 1.0


def default_workers() -> int:
    """Processes to draw on: the CPUs this process may run on, at most :data:`MAX_WORKERS`; 1 in a
    process with another thread that is not a daemon (a server's, a scheduler's): a fork copies
    only the calling thread, and a lock another one holds would never be released in the child.
    A daemon thread (tqdm's monitor, asleep between progress bars) does not stop the fork."""
    if any(t is not threading.current_thread() and not t.daemon for t in threading.enumerate()):
        return 1
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(MAX_WORKERS, cpus))


def draw(job: FigureJob) -> str:
    """The job's figure as a base64 PNG (``plots.png_base64``)."""
    return plots.png_base64(job.figure(*job.args, **job.kwargs))


def shares(costs: Sequence[float], n: int) -> list[list[int]]:
    """Indices of ``costs`` in ``n`` groups of about equal total: longest first, each to the
    group with the least so far; each group in increasing index order."""
    groups: list[list[int]] = [[] for _ in range(n)]
    loads = [0.0] * n
    for i in sorted(range(len(costs)), key=lambda i: -costs[i]):
        g = loads.index(min(loads))
        groups[g].append(i)
        loads[g] += costs[i]
    return [sorted(g) for g in groups]


def _child_draws(jobs: Sequence[FigureJob], indices: list[int], conn: Connection) -> None:
    """In a forked child: draw ``indices`` and send their PNGs, one per line; on an error exit 1
    quietly (the parent draws them again and raises it)."""
    try:
        conn.send_bytes("\n".join(draw(jobs[i]) for i in indices).encode("ascii"))
    except Exception:  # noqa: BLE001  (shown by the parent's own draw)
        sys.exit(1)
    finally:
        conn.close()


def _fork_share(jobs: Sequence[FigureJob], indices: list[int]) -> tuple[BaseProcess, Connection]:
    """(process, receiving end) of a forked child drawing ``indices``."""
    fork = multiprocessing.get_context("fork")
    receiver, sender = fork.Pipe(duplex=False)
    child = fork.Process(target=_child_draws, args=(jobs, indices, sender), daemon=True)
    child.start()
    sender.close()  # the child's copy stays open: the pipe ends when the child is done
    return child, receiver


def _collect(child: BaseProcess, receiver: Connection, expected: int) -> list[str] | None:
    """The child's PNGs, or None when it failed; waits for it to end."""
    try:
        data = receiver.recv_bytes()
    except EOFError:
        data = b""
    receiver.close()
    child.join()
    pngs = data.decode("ascii").split("\n") if data else []
    return pngs if child.exitcode == 0 and len(pngs) == expected else None


def draw_all(jobs: Sequence[FigureJob], workers: int | None = None) -> list[str]:
    """Every job's base64 PNG, in order; on ``workers`` processes (default
    :func:`default_workers`); on this one alone when that is 1, the platform cannot fork or this
    process is a daemon."""
    n = min(default_workers() if workers is None else workers, len(jobs))
    daemon = multiprocessing.current_process().daemon  # a multiprocessing.Pool's worker: no children allowed
    if n < 2 or daemon or "fork" not in multiprocessing.get_all_start_methods():
        return [draw(job) for job in jobs]
    plots.load_matplotlib()  # once here, not in every child
    mine, *theirs = shares([job.cost for job in jobs], n)
    children = [(_fork_share(jobs, share), share) for share in theirs]
    out: dict[int, str] = {}
    try:
        out.update((i, draw(jobs[i])) for i in mine)
    finally:
        results = [(_collect(child, receiver, len(share)), share) for (child, receiver), share in children]
    for pngs, share in results:
        out.update(zip(share, pngs if pngs is not None else [draw(jobs[i]) for i in share]))
    return [out[i] for i in range(len(jobs))]
