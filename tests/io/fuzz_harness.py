"""The readers' fuzz harness: mutate a valid file's bytes, read, and sort the outcome.

A case is one hypothesis-drawn integer ``seed``: its kind is ``kinds[seed % len(kinds)]`` and
:func:`mutate` turns the original bytes into the case's bytes with ``random.Random(seed)`` (one
draw, the cheapest example hypothesis makes, ~0.4 ms; every example is a distinct seed). Kinds cover random finite and non-finite numbers, huge values, wrong units,
unsorted and duplicate stamps, wrong column counts, empty files, binary junk, truncation at a
random byte offset, byte flips and non-UTF-8 bytes.

An outcome is ``read`` (the reader returned and ``check`` accepted the result), ``error`` (the
project's own error, one line, naming the file), ``foreign`` (any other exception, or a project
error that is not one line or does not name the file) or ``hang`` (longer than
:data:`CASE_LIMIT_S`, stopped by SIGALRM). Every test asserts no foreign outcome and no hang,
and that the number of cases run reaches the tier's count.
"""

from __future__ import annotations

import logging
import os
import random
import re
import signal
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from uavpose.errors import UavposeError

CASE_LIMIT_S = 5.0  # a case longer than this is a hang (the slowest reader takes ~0.02 s)
QUICK_CASES = 60
SLOW_CASES = int(os.environ.get("UAVPOSE_FUZZ_CASES", "10000"))  # per reader; the issue asks 10,000
TIERS = [pytest.param(QUICK_CASES, id="quick"), pytest.param(SLOW_CASES, id="slow", marks=pytest.mark.slow)]

TEXT_KINDS = ("flip", "truncate", "nonfinite", "huge", "units", "unsorted", "duplicate", "columns", "delete",
              "empty", "junk", "non_utf8", "zeros")
BINARY_KINDS = ("flip", "flips", "truncate", "zeros", "junk", "empty", "splice")
_NUMBER = re.compile(rb"-?\d+(?:\.\d*)?(?:[eE][-+]?\d+)?")
_NONFINITE = (b"nan", b"inf", b"-inf", b"NaN", b"1e999", b"", b"-", b".")
_HUGE = (b"1e300", b"-1e300", b"9223372036854775807", b"99999999999999999999999", b"1e38", b"4e9", b"0")


class Hang(BaseException):
    """Raised by the SIGALRM guard; a BaseException so no reader's ``except Exception`` eats it."""


def _numbers(rnd: random.Random, data: bytes, choices: tuple[bytes, ...], n: int) -> bytes:
    spans = [m.span() for m in _NUMBER.finditer(data)]
    if not spans:
        return data + rnd.choice(choices)
    out = bytearray(data)
    for a, b in sorted(rnd.sample(spans, min(n, len(spans))), reverse=True):
        out[a:b] = rnd.choice(choices)
    return bytes(out)


def _scale_line(rnd: random.Random, line: bytes) -> bytes:
    """Wrong units: every number on the line times 1e3, 1e-3, 1e9 or 1e-9 (ms, ns, ...)."""
    k = rnd.choice((1e3, 1e-3, 1e9, 1e-9, 100.0, 57.29577951308232))

    def rescale(m: re.Match) -> bytes:
        try:
            return repr(float(m.group()) * k).encode()
        except (ValueError, OverflowError):
            return m.group()
    return _NUMBER.sub(rescale, line)


def _lines(rnd: random.Random, kind: str, data: bytes) -> bytes:
    lines = data.split(b"\n")
    i = rnd.randrange(len(lines))
    if kind == "units":
        for j in rnd.sample(range(len(lines)), min(len(lines), rnd.choice((1, 3, len(lines))))):
            lines[j] = _scale_line(rnd, lines[j])
    elif kind == "unsorted":
        j = rnd.randrange(len(lines))
        lines[i], lines[j] = lines[j], lines[i]
        if rnd.random() < 0.3:
            rnd.shuffle(lines)
    elif kind == "duplicate":
        lines[i:i + 1] = [lines[i]] * rnd.randint(2, 5)
    elif kind == "delete":
        del lines[i:i + rnd.randint(1, 3)]
    else:  # columns: drop or add a field
        sep = b"," if b"," in lines[i] else b" "
        fields = lines[i].split(sep)
        if rnd.random() < 0.5 and len(fields) > 1:
            del fields[rnd.randrange(len(fields))]
        else:
            fields.insert(rnd.randrange(len(fields) + 1), rnd.choice((b"1.5", b"x", b"", b"nan")))
        lines[i] = sep.join(fields)
    return b"\n".join(lines)


def mutate(data: bytes, kind: str, seed: int) -> bytes:
    """The case ``(kind, seed)`` applied to ``data`` (module docstring for the kinds)."""
    rnd = random.Random(seed)
    n = len(data)
    if kind == "empty":
        return rnd.choice((b"", b"\n", b"   \n\n", b"#\n", b"\x00"))
    if kind == "junk":
        return rnd.randbytes(rnd.randint(1, 600))
    if n == 0:
        return data
    if kind in ("flip", "flips"):
        out = bytearray(data)
        for _ in range(rnd.randint(1, 4 if kind == "flip" else 40)):
            out[rnd.randrange(n)] = rnd.randrange(256)
        return bytes(out)
    if kind == "truncate":
        return data[: rnd.randrange(n)]
    if kind == "zeros":
        a = rnd.randrange(n)
        return data[:a] + bytes(min(n - a, rnd.randint(1, 512))) + data[a + rnd.randint(1, 512):]
    if kind == "splice":  # a block of the file copied over another place
        a, b, m = rnd.randrange(n), rnd.randrange(n), rnd.randint(1, 256)
        return data[:a] + data[b:b + m] + data[a + m:]
    if kind == "non_utf8":
        a = rnd.randrange(n + 1)
        return data[:a] + rnd.choice((b"\xff\xfe", b"\xc3", b"\x80abc", b"\xed\xa0\x80")) + data[a:]
    if kind == "nonfinite":
        return _numbers(rnd, data, _NONFINITE, rnd.randint(1, 3))
    if kind == "huge":
        return _numbers(rnd, data, _HUGE, rnd.randint(1, 3))
    return _lines(rnd, kind, data)


@dataclass
class Tally:
    """Outcomes of one reader's cases; ``foreign`` keeps (kind, seed, what) of the first few."""

    reader: str
    counts: dict[str, int] = field(default_factory=lambda: {"read": 0, "error": 0, "foreign": 0, "hang": 0})
    foreign: list[tuple[str, int, str]] = field(default_factory=list)
    seconds: float = 0.0
    distinct: set[tuple[str, int]] = field(default_factory=set)

    @property
    def cases(self) -> int:
        return sum(self.counts.values())

    def add(self, outcome: str, kind: str, seed: int, what: str = "") -> None:
        self.counts[outcome] += 1
        self.distinct.add((kind, seed))
        if outcome in ("foreign", "hang") and len(self.foreign) < 10:
            self.foreign.append((kind, seed, what))

    def line(self) -> str:
        return (f"fuzz {self.reader}: {self.cases} cases ({len(self.distinct)} distinct) in {self.seconds:.1f} s: " +
                ", ".join(f"{k} {v}" for k, v in self.counts.items()))


def _on_alarm(signum, frame):
    raise Hang()


def run_case(tally: Tally, kind: str, seed: int, read: Callable[[], object], check: Callable[[object], None],
             names: tuple[str, ...]) -> None:
    """Run ``read`` once under the time guard and add its outcome to ``tally``.

    ``names``: strings one of which a project error must contain (the file or folder it is about).
    ``check`` raises AssertionError on a returned result that is not valid (counted foreign).
    """
    old = signal.signal(signal.SIGALRM, _on_alarm)
    signal.setitimer(signal.ITIMER_REAL, CASE_LIMIT_S)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            check(read())
        outcome, what = "read", ""
    except Hang:
        outcome, what = "hang", f"longer than {CASE_LIMIT_S} s"
    except UavposeError as e:
        msg = str(e)
        ok = msg and "\n" not in msg and any(n in msg for n in names)
        outcome, what = ("error", "") if ok else ("foreign", f"bad message: {msg[:200]!r}")
    except Exception as e:  # noqa: BLE001 - exactly what the fuzz looks for
        outcome, what = "foreign", f"{type(e).__name__}: {str(e)[:200]}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    tally.add(outcome, kind, seed, what)


@dataclass
class Reader:
    """One reader under fuzz: its name, the files a case may mutate (path -> valid bytes; a case
    mutates one, chosen by its seed, and restores it after), how it is read and checked, and the
    strings one of which its errors must contain (default: the file's name)."""

    name: str
    files: dict[Path, bytes]
    read: Callable[[], object]
    check: Callable[[object], None] = lambda result: None
    names: tuple[str, ...] = ()
    kinds: tuple[str, ...] = TEXT_KINDS


def fuzz(r: Reader, n_cases: int) -> Tally:
    """At least ``n_cases`` hypothesis-drawn cases of ``r`` (fixed seed, no database): each
    mutates one of ``r.files`` and reads under :func:`run_case`."""
    tally = Tally(r.name)
    targets = sorted(r.files)

    @settings(max_examples=n_cases, derandomize=True, database=None, deadline=None,
              phases=[Phase.explicit, Phase.generate], suppress_health_check=list(HealthCheck))
    @given(st.integers(0, 2**32 - 1))
    def run(seed):
        kind, target = r.kinds[seed % len(r.kinds)], targets[(seed // len(r.kinds)) % len(targets)]
        target.write_bytes(mutate(r.files[target], kind, seed))
        run_case(tally, kind, seed, r.read, r.check, r.names or (target.name,))
        if len(targets) > 1:  # the next case may mutate another file: this one back as it was
            target.write_bytes(r.files[target])

    start = time.perf_counter()
    logging.disable(logging.CRITICAL)  # readers log every skipped row; thousands of cases would flood
    try:
        run()
    finally:
        logging.disable(logging.NOTSET)
        for target, data in r.files.items():
            target.write_bytes(data)
    tally.seconds = time.perf_counter() - start
    print(tally.line())
    assert_clean(tally, n_cases)
    return tally


def as_is(*paths: Path) -> dict[Path, bytes]:
    """``Reader.files`` of files as they are now."""
    return {p: p.read_bytes() for p in paths}


def assert_clean(tally: Tally, n_cases: int) -> None:
    """The suite's property: enough cases, none foreign, none hung, and both outcomes seen."""
    assert len(tally.distinct) >= n_cases, tally.line()
    assert tally.counts["foreign"] == 0 and tally.counts["hang"] == 0, (tally.line(), tally.foreign)
    assert tally.counts["error"] > 0, tally.line()  # the mutations do break the files
