"""``uavpose batch``: the tasks of a spec (:mod:`uavpose.app.batch_spec`) fanned out on Ray, or
on a local process pool where Ray is not installed, into one batch folder::

    DIR/batch.json         what this folder is (the spec's path, the task count)
    DIR/spec.yaml          the spec as it was read
    DIR/runs/<name>/       one run folder per task, as uavpose demo / run writes it (atomically)
    DIR/tasks/<name>.json  its row (:mod:`uavpose.app.batch_task`); <name>.starts its starts
    DIR/configs/           the variants' config files of recording tasks
    DIR/results.parquet, results.csv, consistency.json, batch_report.html

Ray (``pip install 'uavpose[cluster]'``): without ``address`` a local Ray is started on this
machine's cores (``workers`` of them); with one (``auto``, ``HOST:PORT``, ``ray://HOST:PORT``)
that cluster runs the tasks, whose paths must then be visible on its nodes. A worker that dies
is retried by Ray (``max_retries`` = the spec's ``retries``); the process pool does the same by
hand. A task's own failure is its row, never retried in the same batch. A re-run of the same
command skips the complete tasks; Ctrl-C (or SIGTERM) stops the workers, and the results of what
finished are written before the interrupt goes on.
"""

from __future__ import annotations

import collections
import fcntl
import json
import logging
import multiprocessing
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

from ..errors import ConfigError, InputError, UavposeError
from ..io.atomic import atomic_write_text
from ..io.output_folder import MARKER, check_output_path
from .batch_results import write_results
from .batch_spec import BatchSpec, Task, load_spec
from .batch_task import completed_row, run_task, worker_died_row

ENGINES = ("auto", "ray", "process")
log = logging.getLogger(__name__)


def ray_available() -> bool:
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


def prepare_batch_dir(out: Path, spec: BatchSpec) -> None:
    """Refuse an ``out`` that is not empty and no batch folder, or that holds or lies in an input;
    then mark it as a batch folder."""
    if out.is_dir() and any(out.iterdir()) and not (out / "batch.json").is_file():
        raise InputError(f"--out {out}: exists, is not empty and is no batch folder (no batch.json); choose "
                         "another folder")
    check_output_path(out, spec.inputs + (str(spec.path),), overwrite=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text("written by uavpose batch\n")
    atomic_write_text(out / "spec.yaml", spec.path.read_text())
    atomic_write_text(out / "batch.json", json.dumps({"spec": str(spec.path.resolve()), "tasks": len(spec.tasks)},
                                                     indent=2) + "\n")


@contextmanager
def batch_lock(out: Path) -> Iterator[None]:
    """An exclusive lock on ``out/.batch.lock``: one batch at a time in a folder."""
    fd = os.open(out / ".batch.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"--out {out}: another uavpose batch is writing this folder now") from None
        yield
    finally:
        os.close(fd)


def _one_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[-1] if text else ''}".strip()


class RayStartError(UavposeError):
    """Ray was asked for and could not start or reach its cluster."""


def start_ray(address: str | None, workers: int | None) -> bool:
    """Ray started here (True) or already running in this process (False); a cluster that does
    not start or answer raises :class:`RayStartError` with Ray's last line."""
    import ray

    if ray.is_initialized():
        return False
    kw = {"num_cpus": workers or os.cpu_count()} if address is None else {}
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, **kw)
    except Exception as e:  # noqa: BLE001 - Ray raises RuntimeError, ConnectionError, ValueError...
        where = "a local Ray" if address is None else f"the Ray cluster at {address}"
        raise RayStartError(f"{where} did not start: {_one_line(e)}") from e
    return True


def run_ray(tasks: list[Task], out: Path, spec: BatchSpec, address: str | None, workers: int | None,
            on_row: Callable[[dict], None], started: bool = False) -> None:
    """``tasks`` as Ray tasks; at most ``workers`` in flight (None: as many as the cluster takes).
    ``started``: Ray was started for this batch (:func:`start_ray`) and is shut down after it."""
    import ray

    if not ray.is_initialized():
        started = start_ray(address, workers)
    remote = ray.remote(num_cpus=1, max_retries=spec.retries, retry_exceptions=False)(run_task)
    queue, pending = collections.deque(tasks), {}
    try:
        while queue or pending:
            while queue and (workers is None or address is None or len(pending) < workers):
                t = queue.popleft()
                pending[remote.remote(t, str(out), spec.reports)] = t
            done, _ = ray.wait(list(pending), num_returns=1)
            t = pending.pop(done[0])
            try:
                on_row(ray.get(done[0]))
            except ray.exceptions.RayError as e:  # the worker died more often than max_retries
                on_row(worker_died_row(t, f"worker died {spec.retries + 1} times: {_one_line(e)}"))
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _pool_round(ex: ProcessPoolExecutor, queue: collections.deque, limit: int, out: Path, spec: BatchSpec,
                on_row: Callable[[dict], None]) -> list[Task]:
    """Run from ``queue`` on ``ex`` until it is empty or the pool breaks; the tasks it broke under."""
    running: dict = {}
    while queue or running:
        while queue and len(running) < limit:
            t = queue.popleft()
            running[ex.submit(run_task, t, str(out), spec.reports)] = t
        done, _ = wait(running, return_when=FIRST_COMPLETED)
        broken = []
        for f in done:
            t = running.pop(f)
            try:
                on_row(f.result())
            except BrokenProcessPool:
                broken.append(t)
        if broken:  # every task then in flight is lost with the pool
            return broken + list(running.values())
    return []


def run_pool(tasks: list[Task], out: Path, spec: BatchSpec, workers: int | None,
             on_row: Callable[[dict], None]) -> None:
    """``tasks`` on a local process pool of ``workers`` processes, a pool that breaks (a worker
    died) replaced and its tasks in flight rerun, each up to ``spec.retries`` times."""
    limit = workers or os.cpu_count() or 1
    queue, lost = collections.deque(tasks), collections.Counter()
    ctx = multiprocessing.get_context("spawn")  # no fork of a process that holds threads (numba, Ray)
    while queue:
        ex = ProcessPoolExecutor(limit, mp_context=ctx)
        try:
            broken = _pool_round(ex, queue, limit, out, spec, on_row)
        except KeyboardInterrupt:
            ex.shutdown(wait=False, cancel_futures=True)
            for p in multiprocessing.active_children():
                p.terminate()
            raise
        ex.shutdown(wait=True)
        for t in reversed(broken):
            lost[t.name] += 1
            if lost[t.name] > spec.retries:
                on_row(worker_died_row(t, f"worker died {lost[t.name]} times (retries: {spec.retries})"))
            else:
                queue.appendleft(t)


def _engine(engine: str, address: str | None) -> str:
    if engine not in ENGINES:
        raise ConfigError(f"--engine: expected one of {list(ENGINES)}, got {engine!r}")
    if engine == "auto":
        engine = "ray" if ray_available() or address is not None else "process"
    if engine == "ray" and not ray_available():
        raise ConfigError("--engine ray / --address: Ray is not installed (pip install 'uavpose[cluster]')")
    if engine == "process" and address is not None:
        raise ConfigError("--address needs Ray (--engine ray or auto)")
    return engine


def run_batch(spec_path: str | Path, out_dir: str | Path, address: str | None = None, workers: int | None = None,
              engine: str = "auto", on_row: Callable[[dict], None] | None = None,
              on_start: Callable[[int, int], None] | None = None) -> dict:
    """Run the spec's tasks into ``out_dir``; returns :func:`uavpose.app.batch_results.write_results`'
    summary, with ``ran`` and ``skipped`` (complete from an earlier run) counts.

    ``on_start(total, skipped)`` is called before the first task, ``on_row(row)`` after each one
    (a progress bar). Everything in the spec is checked before any task starts."""
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers: expected >= 1, got {workers}")
    asked, engine = engine, _engine(engine, address)
    spec = load_spec(spec_path)
    out = Path(out_dir)
    prepare_batch_dir(out, spec)
    with batch_lock(out):
        rows = {t.name: completed_row(out, t) for t in spec.tasks}
        rows = {k: None if r is None else r | {"resumed": True} for k, r in rows.items()}
        todo = [t for t in spec.tasks if rows[t.name] is None]
        skipped = len(spec.tasks) - len(todo)
        if on_start is not None:
            on_start(len(spec.tasks), skipped)

        def record(row: dict) -> None:
            rows[row["name"]] = row
            if on_row is not None:
                on_row(row)

        started = False
        if engine == "ray" and todo:
            try:
                started = start_ray(address, workers)
            except RayStartError as e:
                if asked != "auto" or address is not None:
                    raise
                log.warning("%s; the batch runs on a local process pool instead", e)
                engine = "process"
        try:
            if engine == "ray":
                run_ray(todo, out, spec, address, workers, record, started)
            else:
                run_pool(todo, out, spec, workers, record)
        finally:  # also when interrupted: what finished stays and is tabled
            summary = write_results(out, spec, [rows[t.name] for t in spec.tasks if rows[t.name] is not None])
    return summary | {"engine": engine, "ran": len(todo), "skipped": skipped}


__all__ = ["ENGINES", "RayStartError", "batch_lock", "prepare_batch_dir", "ray_available", "run_batch", "run_pool",
           "run_ray", "start_ray"]
