"""Fuzz every subcommand and every option of ``uavpose`` (issue 20, items 2, 6, 7).

argv is drawn from each subcommand's own options, read off the parser as ``uavpose.cli`` builds
it (a new option is fuzzed without a change here): values valid and not (negative, zero, huge,
nan/inf, non-numeric, empty), paths that do not exist, are a file where a folder is expected, lie
under a file, inside or above an input, and config YAML files with random keys and values.
``uavpose.cli.main`` runs in-process. The property of every case:

- exit status 0, 1 (exactly one line on stderr, ``uavpose: error: ...``, no traceback) or 2
  (argparse's usage error); no exception escapes; no case runs past its time limit;
- nothing is written outside the case's folder, no input file changes, and a refused or stopped
  command leaves no temporary folder or lock behind.

The heavy work (simulate, fuse, VO, draw) is replaced by a stub that records the case got there:
a case either fails in the checks or reaches the work having passed every one of them, and then
the options must be valid by an oracle of their own (``test_cli_fuzz_oracle.py``). The quick
tier runs a few hundred cases; the slow tier 10,000 with a fixed seed and no database, and
prints the counts the issue's closing note quotes.
"""

from __future__ import annotations

import hashlib
import io
import itertools
import os
import shutil
import signal
import tempfile
import time
from collections import Counter
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

import uavpose.app.augment
import uavpose.app.batch_engine
import uavpose.app.export_reference
import uavpose.app.live
import uavpose.app.replay_mavlink
import uavpose.app.demo
import uavpose.app.run
import uavpose.eval.attitude
import uavpose.eval.compare
import uavpose.eval.report
import uavpose.sim.scenarios
import uavpose.vo.images
import uavpose.vo.run
from test_cli_fuzz_cases import CONFIG_NAME, Case, cli_cases
from test_cli_fuzz_oracle import NO_CONFIG, oracle_problems
from uavpose import cli
from uavpose.dataset import Calibration, CameraModel, Dataset, ImuStream, RangeStream, Truth, VoStream
from uavpose.io import write_asl
from uavpose.io.png import encode_png_gray

# The hard guard (SIGALRM) against a case that hangs. No hypothesis deadline: with the work
# stubbed a case takes well under a second on a quiet machine, but 16-18 s were seen at a load
# of 20 on 2 cores, so a deadline measured the machine rather than the CLI.
CASE_SECONDS = 60.0
QUICK_CASES = 300
SLOW_CASES = 10_000

# The work each subcommand does once its checks passed: (module, attribute) replaced by a stub.
WORK = [(uavpose.app.demo, "simulate"), (uavpose.app.demo, "seed_workers"), (uavpose.sim.scenarios, "simulate"), (uavpose.vo.run, "run_vo"),
        (uavpose.app.run, "run_pipeline"), (uavpose.vo.images, "vo_from_images"),
        (uavpose.app.augment, "augmented_dataset"), (uavpose.eval.report, "build_context"),
        (uavpose.eval.compare, "associate_trajectories"), (uavpose.eval.attitude, "associate_trajectories"),
        (uavpose.app.export_reference, "read_px4_reference"), (uavpose.app.batch_engine, "start_ray"),
        (uavpose.app.batch_engine, "run_ray"),
        (uavpose.app.batch_engine, "run_pool"), (uavpose.app.live, "open_connection"),
        (uavpose.app.replay_mavlink, "open_connection")]


CASE_NUMBERS = itertools.count()


class ReachedWork(BaseException):
    """Raised by a stub of the work: every check before it passed."""


class Hang(BaseException):
    """Raised by SIGALRM: the case ran past CASE_SECONDS."""


# ---------------------------------------------------------------- the inputs


def _recording(path: Path, truth_stride: int) -> None:
    """A still 2.5 s recording with a camera, range, VO and ground truth at every
    ``truth_stride``-th IMU stamp (every stream `run` takes), without the marker of a folder
    uavpose wrote: no case may replace it."""
    n = 500
    t = np.arange(n) / 200.0
    rng = np.random.default_rng(0)
    imu = ImuStream(t, 1e-4 * rng.standard_normal((n, 3)),
                    np.tile([0.0, 0.0, 9.81], (n, 1)) + 1e-3 * rng.standard_normal((n, 3)))
    tv = np.linspace(0.0, t[-1], 51)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (len(tv), 1))
    cam = CameraModel(32, 24, 30.0, 30.0, 16.0, 12.0, "radtan", (0.0, 0.0, 0.0, 0.0))
    p = 1e-3 * np.column_stack([np.cos(tv), np.sin(tv), tv])  # not one point: the run's scores need a spread
    ds = Dataset(imu=imu, calib=Calibration(camera=cam), t0_ns=10**18, range=RangeStream(tv, np.full(len(tv), 1.0)),
                 vo=VoStream(tv, p, q), truth=Truth(t[::truth_stride], 1e-3 * np.column_stack(
                     [np.cos(t), np.sin(t), t])[::truth_stride], np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))[::truth_stride]))
    write_asl(ds, path)
    (path / ".uavpose-output").unlink()


def build_inputs(root: Path, truth_stride: int = 10) -> Path:
    """Every input a case may name, under ``root/inputs`` (never written by a case). A real run
    scores against the truth, which needs ``truth_stride`` 1 (at 20 Hz, uavpose run's scoring
    fails after the work: "trajectory.t_s: repeated stamp"; an eval issue, not the CLI's)."""
    inp = root / "inputs"
    _recording(inp / "rec", truth_stride)
    frames = inp / "frames"
    frames.mkdir()
    img = (np.arange(32 * 24).reshape(24, 32) % 251).astype(np.uint8)
    for i in range(3):
        (frames / f"{10**18 + i * 40_000_000}.png").write_bytes(encode_png_gray(img))
    tum = "".join(f"{10**9 + 0.2 * i:.1f} {np.cos(0.3 * i):.6f} {np.sin(0.3 * i):.6f} {0.01 * i} 0 0 0 1\n"
                  for i in range(30))
    (inp / "traj.tum").write_text(tum)
    (inp / "times.txt").write_text("".join(f"{0.04 * i}\n" for i in range(3)))
    (inp / "calib.txt").write_text("P0: 30 0 16 0 0 30 12 0 0 0 1 0\n")
    (inp / "plain.txt").write_text("not a recording\n")
    (inp / "binary.bin").write_bytes(bytes(range(256)))
    (inp / "empty.txt").write_bytes(b"")
    (inp / "good.yaml").write_text("vision:\n  sigma_p_m: 0.5\n")
    (inp / "batch.yaml").write_text("simulations:\n  - {scenario: short-flight, seeds: 0-1}\n")
    return inp


def signature(folder: Path, files_only: bool = False) -> dict[str, tuple]:
    """Every entry under ``folder`` with its size, mtime, inode and mode: any write changes it.
    ``files_only``: a folder is just ("dir",), so one may be replaced by a folder (an empty
    --out is) while every file in it must stay."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for name in dirnames + filenames:
            path = os.path.join(dirpath, name)
            st_ = os.lstat(path)
            is_dir = name in dirnames and files_only
            out[os.path.relpath(path, folder)] = ("dir",) if is_dir else (st_.st_size, st_.st_mtime_ns, st_.st_ino, st_.st_mode)
    return out


def snapshot(folder: Path) -> dict[str, str]:
    """Every entry under ``folder``: a file's sha256, a folder as 'dir'."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        for d in dirnames:
            out[os.path.relpath(os.path.join(dirpath, d), folder)] = "dir"
        for f in filenames:
            p = os.path.join(dirpath, f)
            out[os.path.relpath(p, folder)] = hashlib.sha256(Path(p).read_bytes()).hexdigest()
    return out


# ---------------------------------------------------------------- one case


@dataclass
class Tally:
    """What the cases did: outcome counts, and the problems found (argv and what was wrong)."""

    outcomes: Counter = field(default_factory=Counter)
    problems: list = field(default_factory=list)
    slowest_s: float = 0.0
    body_s: float = 0.0


def _alarm(_signum, _frame) -> None:
    raise Hang()


def _prepare(case_dir: Path, case: Case) -> Path:
    """The case's folder: ``work`` (the cwd) holding a foreign folder, one of uavpose's (a copy of
    ``inputs/run`` when there is one), a file and the config; returns ``work``."""
    work = case_dir / "work"
    (work / "stranger").mkdir(parents=True)
    (work / "stranger/a.txt").write_text("mine")
    run_folder = case_dir.parent.parent / "inputs" / "run"
    if run_folder.is_dir():
        shutil.copytree(run_folder, work / "ours")
    else:
        (work / "ours").mkdir()
        (work / "ours" / ".uavpose-output").write_text("written by uavpose\n")
        (work / "ours/old.txt").write_text("an earlier result")
    (work / "afile").write_text("a file")
    (work / "emptydir").mkdir()
    (work / "locked").mkdir(mode=0o555)  # not writable (except by root, whom nothing stops)
    (work / CONFIG_NAME).write_bytes(case.config.data)
    return work


def _call_main(argv: list[str], limit_s: float) -> tuple[str, str, str]:
    """(outcome, stdout, stderr) of ``cli.main(argv)``: 'exit N', 'reached', 'hang' or
    'foreign <exception>'. stdout encodes strictly as a UTF-8 terminal does, stderr with
    backslashes as Python's own."""
    out = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="strict")
    err = io.TextIOWrapper(io.BytesIO(), encoding="utf-8", errors="backslashreplace")
    signal.setitimer(signal.ITIMER_REAL, limit_s)
    try:
        with redirect_stdout(out), redirect_stderr(err):
            try:
                outcome = f"exit {cli.main(argv)}"
            except SystemExit as e:
                outcome = f"exit {e.code if isinstance(e.code, int) else 1}"
    except ReachedWork:
        outcome = "reached"
    except Hang:
        outcome = "hang"
    except Exception as e:  # what the property forbids: an exception escaping main
        outcome = f"foreign {type(e).__name__}: {e}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
    out.flush(), err.flush()
    return outcome, out.buffer.getvalue().decode("utf-8", "replace"), err.buffer.getvalue().decode("utf-8", "replace")


def _config_given(argv: list[str]) -> str | None:
    """The ``--config`` value argparse takes (the last one given), or None."""
    at = [k for k, a in enumerate(argv[:-1]) if a == "--config"]
    return argv[at[-1] + 1] if at else None


def _outcome_problems(outcome: str, stderr: str, case: Case) -> list[str]:
    if outcome in ("exit 0", "exit 2", "reached"):
        return []
    if outcome != "exit 1":
        return [outcome]
    lines = stderr.strip().splitlines()
    if len(lines) != 1 or not lines[0].startswith("uavpose: error: ") or "Traceback" in stderr:
        return [f"exit 1 without one error line: {stderr[-300:]!r}"]
    if case.config.all_default and _config_given(case.argv) == CONFIG_NAME and lines[0].startswith(
            f"uavpose: error: {CONFIG_NAME}") and case.argv.count(CONFIG_NAME) == 1:
        return [f"a config of defaults refused: {lines[0]}"]  # the config's own errors begin with its path
    return []


def _leftovers(case_dir: Path) -> list[str]:
    return [os.path.join(d, n) for d, dirs, files in os.walk(case_dir) for n in dirs + files if ".uavpose-" in n
            and not n.endswith("-output")]


def run_case(case: Case, root: Path, inputs_before: dict[str, tuple], tally: Tally,
             limit_s: float = CASE_SECONDS) -> None:
    """Run ``case`` in a fresh folder under ``root/cases`` and record its outcome and problems."""
    case_dir = root / "cases" / f"case{next(CASE_NUMBERS)}"
    work = _prepare(case_dir, case)
    kept = {k: v for k, v in signature(work, files_only=True).items() if not k.startswith("ours")}
    argv = [a.replace("@/", f"{work}/") for a in case.argv]
    cwd = os.getcwd()
    os.chdir(work)
    try:
        t = time.perf_counter()
        outcome, _, stderr = _call_main(argv, limit_s)
        if os.environ.get("FUZZ_DEBUG"):  # one line per case, to see where the cases end and their cost
            print("CASE", case.command, outcome, f"{time.perf_counter() - t:.4f}", stderr.strip().splitlines()[-1:])
        tally.slowest_s = max(tally.slowest_s, time.perf_counter() - t)
        problems = _outcome_problems(outcome, stderr, case)
        if outcome == "reached":
            ns = cli.build_parser().parse_args(argv)
            problems += oracle_problems(case.command, ns, case.config, work)
    finally:
        os.chdir(cwd)
    after = signature(work, files_only=True)
    problems += [f"changed or removed: {k}" for k, v in kept.items() if after.get(k) != v]
    problems += [f"left behind: {p}" for p in _leftovers(case_dir)]
    if signature(root / "inputs") != inputs_before:
        problems.append("an input changed")
        raise AssertionError(f"{argv}: an input changed")  # the inputs of later cases are no longer known
    problems += [f"written outside the case: {p.name}" for p in root.iterdir() if p.name not in ("inputs", "cases")]
    problems += [f"written outside the case: cases/{p.name}" for p in (root / "cases").iterdir() if p != case_dir]
    shutil.rmtree(case_dir)
    tally.outcomes[outcome if not outcome.startswith("foreign") else "foreign"] += 1
    tally.problems += [(argv, p) for p in problems]


# ---------------------------------------------------------------- the two tiers


def _reached(*_args, **_kwargs):
    raise ReachedWork()


def stub_work(mp: pytest.MonkeyPatch) -> None:
    """Replace the work of every subcommand (WORK) by a stub that raises ReachedWork."""
    for module, name in WORK:
        mp.setattr(module, name, _reached)
    parser = cli.build_parser()  # argparse parses statelessly: one parser serves every case
    mp.setattr(cli, "build_parser", lambda: parser)


@contextmanager
def fuzz_root(tmp_path: Path, truth_stride: int = 10) -> Iterator[Path]:
    """A folder with the inputs and ``cases/``, SIGALRM raising Hang, and SIGALRM and SIGTERM as
    they were afterwards. On a RAM disk when there is one: a case makes and removes a few
    folders, 25 times faster there."""
    shm = Path("/dev/shm")
    root = Path(tempfile.mkdtemp(prefix="uavpose-cli-fuzz-", dir=shm)) if os.access(shm, os.W_OK) else tmp_path
    build_inputs(root, truth_stride)
    (root / "cases").mkdir()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGALRM, signal.SIGTERM)}
    signal.signal(signal.SIGALRM, _alarm)
    try:
        yield root
    finally:
        for s, h in handlers.items():
            signal.signal(s, h)
        if root != tmp_path:
            shutil.rmtree(root)


@pytest.fixture()
def workspace(tmp_path, monkeypatch):
    """The fuzz folder (:func:`fuzz_root`), the work replaced by stubs."""
    stub_work(monkeypatch)
    with fuzz_root(tmp_path) as root:
        yield root


def fuzz(root: Path, cases: int) -> Tally:
    """``cases`` cases (fixed seed, no database); the tally of what they did."""
    tally = Tally()
    hashes = snapshot(root / "inputs")
    inputs_before = signature(root / "inputs")

    @seed(20)
    @settings(max_examples=cases, database=None, deadline=None, derandomize=False,
              suppress_health_check=list(HealthCheck), print_blob=False)
    @given(case=cli_cases())
    def one(case: Case) -> None:
        t = time.perf_counter()
        run_case(case, root, inputs_before, tally)
        tally.body_s += time.perf_counter() - t

    one()
    assert snapshot(root / "inputs") == hashes
    return tally


def _report(tally: Tally, elapsed_s: float) -> str:
    n = sum(tally.outcomes.values())
    shown = "\n".join(f"  {argv}: {p}" for argv, p in tally.problems[:15])
    return (f"{n} cases in {elapsed_s:.1f} s (slowest {tally.slowest_s:.2f} s, in the cases {tally.body_s:.1f} s): "
            f"{dict(sorted(tally.outcomes.items()))}; "
            f"foreign exceptions {tally.outcomes['foreign']}, hangs {tally.outcomes['hang']}, "
            f"problems {len(tally.problems)}\n{shown}")


def test_cli_fuzz_quick(workspace):
    t = time.perf_counter()
    tally = fuzz(workspace, int(os.environ.get("FUZZ_QUICK_CASES", QUICK_CASES)))
    print(_report(tally, time.perf_counter() - t))
    assert tally.problems == [], _report(tally, time.perf_counter() - t)
    assert tally.outcomes["reached"] > 0 and tally.outcomes["exit 1"] > 0 and tally.outcomes["exit 2"] > 0


@pytest.mark.slow
def test_cli_fuzz_10000_cases(workspace):
    t = time.perf_counter()
    tally = fuzz(workspace, SLOW_CASES)
    print(_report(tally, time.perf_counter() - t))
    assert sum(tally.outcomes.values()) >= SLOW_CASES
    assert (tally.outcomes["foreign"], tally.outcomes["hang"]) == (0, 0)
    assert tally.problems == [], _report(tally, time.perf_counter() - t)


@pytest.mark.parametrize("work, expect", [(lambda *a, **k: time.sleep(60), "hang"), (lambda *a, **k: [][1], "foreign")])
def test_the_harness_reports_a_hang_and_a_foreign_exception(workspace, monkeypatch, work, expect):
    """The property can fail: work that hangs or raises IndexError is counted and reported."""
    monkeypatch.setattr(uavpose.eval.report, "build_context", work)
    tally = Tally()
    run_case(Case("report", ["report", "ours"], NO_CONFIG), workspace, signature(workspace / "inputs"), tally, limit_s=0.5)
    assert tally.outcomes[expect] == 1 and tally.problems[0][1].startswith(expect)


def test_the_harness_refuses_a_write_into_the_inputs(workspace, monkeypatch):
    """``report`` writes RUN_DIR/report.html: given an input folder, with the drawing stubbed to
    return, it changes the inputs, and the case fails."""
    monkeypatch.setattr(uavpose.eval.report, "build_context", lambda run_dir, workers=None: {})
    monkeypatch.setattr(uavpose.eval.report, "render_report", lambda context: "<html></html>")
    case = Case("report", ["report", "../../../inputs/frames"], NO_CONFIG)
    with pytest.raises(AssertionError, match="an input changed"):
        run_case(case, workspace, signature(workspace / "inputs"), Tally())
