"""``uavpose batch`` end to end (uavpose.app.batch_engine): the process pool that runs without Ray
(forced here), a task that fails on purpose, an interrupted batch and its resume, the consistency
over runs against ``uavpose demo --seeds``'s, the batch report in headless Chromium, and
``--address`` on a real Ray head started on loopback (``ray start --head``) with a worker killed
mid-batch: the same results as the pool's.

The head runs in its own session, started and stopped here by its process group (never
``ray stop``, which would end every Ray on the machine)."""

from __future__ import annotations

import json
import math
import os
import secrets
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from uavpose.app import batch_engine
from uavpose.app.batch_engine import run_batch
from uavpose.app.demo import map_demo_config, run_demo

SEEDS = (0, 1)
CHROMIUM = next((c for c in ("/usr/bin/chromium", shutil.which("chromium")) if c and Path(c).exists()), None)


def write_spec(folder: Path, seeds=SEEDS, bad_recording: bool = True) -> Path:
    """Short map-model flights and, on purpose, a recording whose IMU file is corrupt."""
    folder.mkdir(parents=True, exist_ok=True)
    text = f"simulations:\n  - {{scenario: short-flight, seeds: {list(seeds)}, slow_error: map}}\nreports: false\n"
    if bad_recording:
        imu = folder / "corrupt" / "mav0" / "imu0"
        imu.mkdir(parents=True, exist_ok=True)
        (imu / "data.csv").write_text("#timestamp,w\nxx,yy\n")
        text += "recordings:\n  - {input: corrupt}\n"
    (folder / "spec.yaml").write_text(text)
    return folder / "spec.yaml"


def metric_rows(out: Path) -> dict[str, dict]:
    skip = ("host", "pid", "started_s", "wall_s", "resumed", "attempts")
    return {r["name"]: {k: v for k, v in r.items() if k not in skip} for r in pq.read_table(out / "results.parquet").to_pylist()}


def assert_same_metrics(a: dict[str, dict], b: dict[str, dict], tol: float = 1e-12) -> None:
    assert a.keys() == b.keys()
    for name in a:
        for k in a[name].keys() | b[name].keys():
            u, v = a[name].get(k), b[name].get(k)
            if isinstance(u, float) and isinstance(v, float):
                assert (math.isnan(u) and math.isnan(v)) or abs(u - v) <= tol, (name, k, u, v)
            else:
                assert u == v, (name, k, u, v)


class _Interrupt:
    """on_row that raises KeyboardInterrupt (as Ctrl-C would) once the first task has finished."""

    def __init__(self) -> None:
        self.seen: list[str] = []

    def __call__(self, row: dict) -> None:
        self.seen.append(row["name"])
        raise KeyboardInterrupt


@pytest.fixture(scope="module")
def pool_batch(tmp_path_factory) -> dict:
    """The spec on the process pool with Ray reported absent: first interrupted after one task,
    then the same command again (the resume)."""
    root = tmp_path_factory.mktemp("batch-pool")
    spec = write_spec(root)
    out = root / "out"
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(batch_engine, "ray_available", lambda: False)
        stop = _Interrupt()
        with pytest.raises(KeyboardInterrupt):
            run_batch(spec, out, workers=2, on_row=stop)
        after_interrupt = json.loads((out / "consistency.json").read_text()), sorted(
            p.stem for p in (out / "tasks").glob("*.json"))
        runs_after_interrupt = sorted(p.name for p in (out / "runs").iterdir()) if (out / "runs").exists() else []
        summary = run_batch(spec, out, workers=2)
    return {"out": out, "spec": spec, "summary": summary, "first": stop.seen, "rows_after_interrupt": after_interrupt[1],
            "runs_after_interrupt": runs_after_interrupt}


@pytest.mark.slow
class TestProcessPool:
    def test_without_ray_the_pool_runs_every_task(self, pool_batch):
        s = pool_batch["summary"]
        assert s["engine"] == "process" and s["tasks"] == 3 and s["ok"] == 2
        rows = metric_rows(pool_batch["out"])
        for seed in SEEDS:
            r = rows[f"short-flight-map-s{seed:03d}__default"]
            assert r["status"] == "ok" and r["error"] is None and r["seed"] == seed
            assert r["fused.x.rmse"] > 0 and r["pose_nees.mean"] > 0 and r["nis.visual_pose.accepted"] > 0
            run = pool_batch["out"] / "runs" / r["name"]
            assert {"trajectory.tum", "metrics.json", "states.csv", "config.yaml", ".uavpose-output"} <= {
                p.name for p in run.iterdir()}

    def test_the_failed_task_says_why_and_the_others_finish(self, pool_batch):
        r = metric_rows(pool_batch["out"])["corrupt__default"]
        assert r["status"] == "failed"
        assert re.search(r"imu0/data.csv: .*expected 7 fields, got 2", r["error"]) and "\n" not in r["error"]
        assert r["fused.x.rmse"] is None
        csv_lines = (pool_batch["out"] / "results.csv").read_text().splitlines()
        assert len(csv_lines) == 4 and any("failed" in line and "expected 7 fields" in line for line in csv_lines)
        assert [f["name"] for f in pool_batch["summary"]["failed"]] == ["corrupt__default"]

    def test_interrupted_batch_keeps_what_finished_and_the_rerun_runs_only_the_rest(self, pool_batch):
        first = pool_batch["first"]
        assert len(first) == 1 and pool_batch["rows_after_interrupt"] == first
        complete = [n for n in pool_batch["runs_after_interrupt"] if not n.startswith(".")]
        assert complete == ([first[0]] if first[0] != "corrupt__default" else [])  # no half run folder
        s = pool_batch["summary"]
        done_ok = 0 if first[0] == "corrupt__default" else 1
        assert s["skipped"] == done_ok and s["ran"] == 3 - done_ok
        starts = {p.stem: len(p.read_text().splitlines()) for p in (pool_batch["out"] / "tasks").glob("*.starts")}
        if done_ok:
            assert starts[first[0]] == 1  # never run again

    def test_consistency_over_runs_is_the_demos(self, pool_batch):
        c = json.loads((pool_batch["out"] / "consistency.json").read_text())["short-flight-map__default"]
        demo = run_demo(list(SEEDS), None, map_demo_config("short-flight"), report=False)["mean"]["consistency"]
        assert c["runs"] == len(SEEDS)
        for key in ("pose_nees", "state_nees"):
            assert c[key]["mean"] == pytest.approx(demo[key]["mean"], rel=1e-12, abs=0)
            assert c[key]["fraction_inside"] == demo[key]["fraction_inside"]
        for kind, row in demo["nis"].items():
            assert c["nis"][kind]["mean_nis"] == pytest.approx(row["mean_nis"], rel=1e-12, abs=0)
            assert c["nis"][kind]["accepted"] == row["accepted"]

    def test_a_second_rerun_runs_nothing(self, pool_batch):
        s = run_batch(pool_batch["spec"], pool_batch["out"], engine="process", workers=1)
        assert s["skipped"] == 2 and s["ran"] == 1  # only the failed task is tried again


@pytest.mark.slow
@pytest.mark.skipif(CHROMIUM is None, reason="headless Chromium not installed (/usr/bin/chromium)")
def test_batch_report_opens_in_chromium_with_every_figure(pool_batch, tmp_path):
    html = pool_batch["out"] / "batch_report.html"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-sync",
           f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=10000", "--dump-dom", html.as_uri()]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    body = re.search(r"<body\b([^>]*data-report-ready[^>]*)>", res.stdout)
    assert body is not None, "the page's load marker never ran"
    marks = {k: int(v) for k, v in re.findall(r'data-([a-z-]+)="(\d+)"', body.group(1))}
    assert marks["images-total"] == 4  # Table 2 fused, VO, ATE/scale/timings, consistency
    assert marks["images-ok"] == marks["images-total"] and marks["errors"] == 0
    assert "corrupt__default" in res.stdout and "Failures (1)" in res.stdout


def test_a_batch_of_one_failing_task(tmp_path):
    """Quick tier: the pool, the results and the report with nothing but a failure."""
    spec = tmp_path / "spec.yaml"
    imu = tmp_path / "rec" / "mav0" / "imu0"
    imu.mkdir(parents=True)
    (imu / "data.csv").write_text("#timestamp\n")
    spec.write_text("recordings:\n  - {input: rec, name: empty}\n")
    s = run_batch(spec, tmp_path / "out", engine="process", workers=1)
    assert s["ok"] == 0 and [f["name"] for f in s["failed"]] == ["empty__default"]
    assert "imu0" in s["failed"][0]["error"]
    assert (tmp_path / "out" / "batch_report.html").read_text().count("<img") == 3


def _ray_that_does_not_start(mp: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray")
    mp.setattr(batch_engine, "ray_available", lambda: True)
    mp.setattr(ray, "is_initialized", lambda: False)

    def init(**kw):
        raise RuntimeError("Timed out waiting for file /tmp/ray/session_x/gcs_server_port")

    mp.setattr(ray, "init", init)


def test_a_local_ray_that_does_not_start_leaves_the_batch_to_the_pool(tmp_path, monkeypatch, caplog):
    """engine auto: a local Ray that times out (as on a loaded machine) is said once and the pool
    runs the tasks; engine ray, asked for by name, is refused with Ray's line instead."""
    _ray_that_does_not_start(monkeypatch)
    spec = tmp_path / "spec.yaml"
    (tmp_path / "rec" / "mav0" / "imu0").mkdir(parents=True)
    (tmp_path / "rec" / "mav0" / "imu0" / "data.csv").write_text("#timestamp\n")
    spec.write_text("recordings:\n  - {input: rec, name: empty}\nreports: false\n")
    with caplog.at_level("WARNING", logger="uavpose.app.batch_engine"):
        s = run_batch(spec, tmp_path / "out", workers=1)
    assert s["engine"] == "process" and s["ran"] == 1 and [f["name"] for f in s["failed"]] == ["empty__default"]
    assert [r.getMessage() for r in caplog.records] == [
        "a local Ray did not start: RuntimeError: Timed out waiting for file /tmp/ray/session_x/gcs_server_port; "
        "the batch runs on a local process pool instead"]
    with pytest.raises(batch_engine.RayStartError, match="^a local Ray did not start: RuntimeError: Timed out"):
        run_batch(spec, tmp_path / "out2", workers=1, engine="ray")


SRC = Path(__file__).resolve().parents[2] / "src"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head():
    pytest.importorskip("ray")
    port = _free_port()
    temp = tempfile.mkdtemp(prefix="rayt", dir="/tmp")  # short: Ray's socket paths must fit 107 bytes
    # Ray >= 2.61 starts a head with token authentication only: one token for the head and this
    # driver (``ray get-auth-token --generate`` does the same for a user's cluster)
    token_before = os.environ.get("RAY_AUTH_TOKEN")
    os.environ["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    cmd = [str(Path(sys.executable).parent / "ray"), "start", "--head", "--block", f"--port={port}",
           "--node-ip-address=127.0.0.1", "--num-cpus=2", "--include-dashboard=false", f"--temp-dir={temp}",
           "--disable-usage-stats"]
    head = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                break
        time.sleep(0.5)
    else:
        os.killpg(head.pid, signal.SIGKILL)
        pytest.fail("the Ray head did not open its port within 120 s")
    yield {"address": f"127.0.0.1:{port}", "session": head.pid}
    if token_before is None:
        os.environ.pop("RAY_AUTH_TOKEN", None)
    else:
        os.environ["RAY_AUTH_TOKEN"] = token_before
    os.killpg(head.pid, signal.SIGTERM)
    try:
        head.wait(5)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(head.pid, signal.SIGKILL)  # what is left of the head's own session
    except ProcessLookupError:
        pass
    head.wait(10)
    shutil.rmtree(temp, ignore_errors=True)


def _task_workers(session: int) -> list[int]:
    """Pids of the head's Ray workers running a batch task now (process title ``ray::run_task``)."""
    pids = []
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            if os.getsid(int(p.name)) == session and (p / "cmdline").read_bytes().startswith(b"ray::run_task"):
                pids.append(int(p.name))
        except (OSError, ProcessLookupError):
            continue
    return pids


def _kill_one_worker(session: int, killed: list[int], stop: threading.Event) -> None:
    while not stop.is_set():
        pids = _task_workers(session)
        if pids:
            time.sleep(1.0)  # mid-task
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])
            return
        time.sleep(0.2)


@pytest.mark.slow
def test_address_batch_with_a_killed_worker_equals_the_pool_without_ray(ray_head, tmp_path, pool_batch):
    spec = pool_batch["spec"]  # the same inputs: the rows must be equal to the last bit
    killed: list[int] = []
    stop = threading.Event()
    killer = threading.Thread(target=_kill_one_worker, args=(ray_head["session"], killed, stop), daemon=True)
    killer.start()
    try:
        s = run_batch(spec, tmp_path / "out", address=ray_head["address"], workers=2)
    finally:
        stop.set()
        killer.join(10)
    assert s["engine"] == "ray" and s["ran"] == 3 and s["ok"] == 2
    assert len(killed) == 1, "no batch task was seen running on the head's workers"
    starts = {p.stem: p.read_text().splitlines() for p in (tmp_path / "out" / "tasks").glob("*.starts")}
    rerun = [name for name, lines in starts.items() if len(lines) == 2]
    assert len(rerun) == 1 and f" {killed[0]} " in starts[rerun[0]][0]  # the killed one, started again
    assert all(len(lines) == 1 for name, lines in starts.items() if name not in rerun)
    assert_same_metrics(metric_rows(tmp_path / "out"), metric_rows(pool_batch["out"]))
    assert sorted(metric_rows(tmp_path / "out")) == sorted([f"short-flight-map-s{s:03d}__default" for s in SEEDS]
                                                           + ["corrupt__default"])
