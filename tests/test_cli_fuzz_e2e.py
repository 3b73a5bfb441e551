"""The CLI fuzz cases that pass every check, run for real (issue 20, item 7): valid-looking
options must not crash in the work either.

A case of ``test_cli_fuzz.py``'s generator is first run with the work stubbed; only one that
reaches the work with its outputs inside its own folder is then run for real on the tiny inputs
(a still 2.5 s recording, three 32x24 frames, a 30-pose trajectory). ``demo`` and simulated
frames are left out: minutes each (their own tests run them). The property is the fuzz suite's:
exit 0, or 1 with one error line; nothing else escapes, nothing runs past its time limit,
nothing outside the case's folder and no input changes.
"""

from __future__ import annotations

import time

import pytest
from hypothesis import HealthCheck, assume, given, seed, settings

from test_cli_fuzz import Tally, fuzz_root, run_case, signature, snapshot, stub_work
from test_cli_fuzz_cases import Case, cli_cases
from uavpose import cli

REAL_CASES = 12  # about 40 s: a real run or report draws its figures, seconds each
REAL_LIMIT_S = 120.0  # one real case on the tiny inputs takes about a second


def _worth_running(case: Case) -> bool:
    """Not demo (the paper's flight, minutes), nor live or replay-mavlink (sessions on sockets), nor simulated frames or the long scenario; not
    export-reference (no ULog among the inputs: its reader is the readers' fuzz's) nor a report
    of a folder that is no run folder (the reader's refusal, nothing drawn)."""
    if case.command in ("demo", "export-reference", "live", "replay-mavlink"):
        return False  # live and replay-mavlink: network sessions until stopped (their own tests run them)
    if case.command == "simulate":
        return "--images" not in case.argv and "short-flight" in case.argv
    return case.command != "report" or case.argv[-1] == "ours"


def _outputs_inside_the_case(case: Case) -> bool:
    """``--out`` and ``--json`` are in the case's folder (not beside the shared inputs, which a
    real run would then write)."""
    ns = cli.build_parser().parse_args(case.argv)
    return not any(str(getattr(ns, dest, None) or "").startswith("../") for dest in ("out", "json"))


@pytest.fixture()
def real_workspace(tmp_path, monkeypatch):
    """The fuzz folder, with a run folder (``inputs/run``) that each case gets a copy of as ``ours``."""
    with fuzz_root(tmp_path, truth_stride=1) as root:
        monkeypatch.chdir(root / "inputs")
        assert cli.main(["run", "rec", "--out", "run"]) == 0
        monkeypatch.undo()
        yield root


@pytest.mark.slow
def test_cli_cases_that_pass_the_checks_run_for_real(real_workspace):
    root = real_workspace
    hashes, before = snapshot(root / "inputs"), signature(root / "inputs")
    probe, real = Tally(), Tally()
    t = time.perf_counter()

    @seed(21)
    @settings(max_examples=REAL_CASES, database=None, deadline=None, suppress_health_check=list(HealthCheck),
              print_blob=False)
    @given(case=cli_cases())
    def one(case: Case) -> None:
        assume(_worth_running(case))
        n = probe.outcomes["reached"]
        with pytest.MonkeyPatch.context() as mp:
            stub_work(mp)
            run_case(case, root, before, probe)
            assume(probe.outcomes["reached"] > n and _outputs_inside_the_case(case))
        run_case(case, root, before, real, REAL_LIMIT_S)

    one()
    n = sum(real.outcomes.values())
    shown = "\n".join(f"  {argv}: {p}" for argv, p in real.problems[:10])
    print(f"{n} real cases in {time.perf_counter() - t:.1f} s (slowest {real.slowest_s:.1f} s): "
          f"{dict(sorted(real.outcomes.items()))}\n{shown}")
    assert n >= REAL_CASES // 2 and real.outcomes["exit 0"] > 0
    assert real.problems == [] and probe.problems == []
    assert snapshot(root / "inputs") == hashes
