"""Robust reading of timestamped text tables (csv or whitespace), with a per-stream read report.

Policy (the same for every text reader in ``uavpose.io``; docs/design.md section 9):

* Blank lines and lines starting with ``#`` are not rows. A first line that does not parse and
  holds letters is a header (``timestamp,x,y``) and not a row either. Every other line is a row.
* A row is **malformed** when it has the wrong number of fields, a field that is not a number,
  a non-finite value (NaN, inf) where the stream allows none, or fails a stream's own check
  (e.g. a quaternion that is not unit). Malformed rows are skipped.
* A row whose stamp was already seen is a **duplicate** (the first one is kept).
* Rows left out of the longest strictly increasing run of stamps are **backwards** (out of order;
  a single corrupted stamp costs one row, not the rest of the file).
* ``rows = used + malformed + duplicate + backwards``. Counts go to a :class:`ReadReport` that the
  readers store under ``dataset.meta["read_report"][stream]`` (as a dict) and log as a warning.
* More than ``MAX_BAD_FRACTION`` (1 %) of the rows malformed or backwards, or no usable row, is an
  :class:`InputError` naming the file, the first bad line (1-based) and the problem. Duplicates
  alone never fail a file.
* Bytes that are not UTF-8 are replaced, so they only make their row malformed.
"""

from __future__ import annotations

import bisect
import logging
import math
import re
from dataclasses import asdict, dataclass
from decimal import InvalidOperation
from pathlib import Path

import numpy as np

from ..errors import InputError
from .stamps import parse_ns, stamp_ns
from .table_arrow import parse_clean_rows

log = logging.getLogger(__name__)

MAX_BAD_FRACTION = 0.01  # malformed + backwards rows tolerated, as a fraction of the rows [-]
_UNIT_RE = re.compile(r"\[([^\]]*)\]")


@dataclass
class ReadReport:
    """What a reader did with one stream's rows. ``gaps`` is informational (not in the sum)."""

    rows: int = 0
    used: int = 0
    malformed: int = 0
    duplicate: int = 0
    backwards: int = 0
    gaps: int = 0
    first_problem: str = ""
    row_word: str = "line"  # what a row is called in messages: "line" (text) or "message" (bags)

    def as_dict(self) -> dict:
        d = asdict(self)
        del d["row_word"]
        return d

    def note(self, line_no: int, problem: str) -> None:
        if not self.first_problem:
            self.first_problem = f"{self.row_word} {line_no}: {problem}"


@dataclass
class Table:
    """Parsed rows of one file: exact int64 stamps, float values, 1-based line numbers."""

    path: Path
    header: list[str]  # column names of the header line (units stripped), [] when none
    units: list[str]  # the bracketed unit of each header column, "" when none
    comments: list[str]  # every comment line, without the leading '#'
    t_ns: np.ndarray
    values: np.ndarray
    line_no: np.ndarray
    report: ReadReport

    def drop(self, bad: np.ndarray, problem: str) -> Table:
        """A table without the rows where ``bad`` is true; they count as malformed."""
        bad = np.asarray(bad, dtype=bool)
        if bad.any():
            self.report.malformed += int(bad.sum())
            self.report.note(int(self.line_no[np.argmax(bad)]), problem)
        keep = ~bad
        return Table(self.path, self.header, self.units, self.comments, self.t_ns[keep],
                     self.values[keep], self.line_no[keep], self.report)

    def column(self, name: str) -> int | None:
        """Index among the value columns (time excluded) of header column ``name``, if present."""
        try:
            return self.header.index(name) - 1
        except ValueError:
            return None


def split_header(line: str, sep: str | None) -> tuple[list[str], list[str]]:
    """Column names and bracketed units of a header line such as ``#timestamp [ns],w_x [rad s^-1]``."""
    fields = [f.strip() for f in line.lstrip("#").split(sep)]
    units = [(m.group(1).strip() if (m := _UNIT_RE.search(f)) else "") for f in fields]
    names = [_UNIT_RE.sub("", f).strip() for f in fields]
    return names, units


def _lines(path: Path) -> list[str]:
    try:
        return path.read_bytes().decode("utf-8", errors="replace").splitlines()
    except OSError as e:
        raise InputError(f"{path}: cannot read ({e.strerror or e})") from e


def _looks_like_header(text: str) -> bool:
    try:
        float(text)
        return False
    except ValueError:
        return any(c.isalpha() for c in text)


def read_table(path: str | Path, ncols: int | tuple[int, ...] | None, sep: str | None = ",",
               time_unit: str = "ns", nan_ok: tuple[int, ...] = ()) -> Table:
    """Parse ``path`` into a :class:`Table` (time in column 0), counting malformed rows.

    ``ncols``: allowed total column counts (time included); None takes the header's count, or the
    first row's. ``nan_ok``: value columns (time excluded) where NaN/inf are allowed and stored as
    NaN. Duplicates and order are left to :func:`finish`.
    """
    path = Path(path)
    comments: list[str] = []
    header: list[str] = []
    units: list[str] = []
    texts: list[str] = []  # the data lines, stripped
    line_nos: list[int] = []
    for i, raw in enumerate(_lines(path), start=1):
        text = raw.strip()
        if not text:
            continue
        if text.startswith("#"):
            comments.append(text[1:].strip())
            if not texts and (sep is None or sep in text):
                header, units = split_header(text, sep)
            continue
        if not texts and not header and _looks_like_header(text.split(sep)[0]):
            header, units = split_header(text, sep)
            continue
        texts.append(text)
        line_nos.append(i)
    if ncols is None:
        ncols = len(header) if len(header) > 1 else (len(texts[0].split(sep)) if texts else 1)
    allowed = (ncols,) if isinstance(ncols, int) else tuple(ncols)
    width = max(allowed)
    report = ReadReport(rows=len(texts))
    fast = parse_clean_rows(texts, width, sep, time_unit, nan_ok)
    if fast is not None:
        return Table(path, header, units, comments, *fast, np.array(line_nos, dtype=np.int64), report)
    rows = [(i, text.split(sep)) for i, text in zip(line_nos, texts)]
    fast = _parse_rows_at_once(rows, allowed, width, time_unit, nan_ok)
    if fast is not None:
        return Table(path, header, units, comments, *fast, report)
    t_list: list[int] = []
    v_list: list[list[float]] = []
    n_list: list[int] = []
    for line_no, fields in rows:
        problem = _parse_row(fields, allowed, width, time_unit, nan_ok, t_list, v_list)
        if problem:
            report.malformed += 1
            report.note(line_no, problem)
        else:
            n_list.append(line_no)
    values = np.array(v_list, dtype=float).reshape(len(v_list), width - 1)
    return Table(path, header, units, comments, np.array(t_list, dtype=np.int64), values,
                 np.array(n_list, dtype=np.int64), report)


def _parse_rows_at_once(rows: list[tuple[int, list[str]]], allowed: tuple[int, ...], width: int, time_unit: str,
                        nan_ok: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(t_ns, values, line_no) of rows that all have ``width`` fields, all parse and are finite
    where they must be: what :func:`_parse_row` gives row by row, with numpy's parse (Python's
    float()) of all values at once. None when any row is not so (then the rows are parsed one by one)."""
    if not rows or width not in allowed or any(len(f) != width for _, f in rows):
        return None
    try:
        values = np.array([f[1:] for _, f in rows], dtype=float).reshape(len(rows), width - 1)
        t_ns = np.array([stamp_ns(f[0], time_unit) for _, f in rows], dtype=np.int64)
    except (ValueError, ArithmeticError, InvalidOperation, OverflowError):
        return None
    strict = np.setdiff1d(np.arange(width - 1), np.array(nan_ok, dtype=int))
    if not np.isfinite(values[:, strict]).all():
        return None
    values[~np.isfinite(values)] = np.nan  # inf in a nan_ok column is stored as NaN, as row by row
    return t_ns, values, np.array([n for n, _ in rows], dtype=np.int64)


def _parse_row(fields: list[str], allowed: tuple[int, ...], width: int, time_unit: str,
               nan_ok: tuple[int, ...], t_out: list[int], v_out: list[list[float]]) -> str:
    """Append the parsed row to ``t_out``/``v_out`` and return "", or return the problem."""
    if len(fields) not in allowed:
        return f"expected {' or '.join(map(str, allowed))} fields, got {len(fields)}"
    try:
        t_ns = parse_ns(fields[0], time_unit)
    except (ValueError, ArithmeticError, InvalidOperation):
        return f"bad timestamp {fields[0].strip()[:30]!r}"
    try:
        vals = [float(f) for f in fields[1:]]
    except ValueError:
        return "a field is not a number"
    for j, v in enumerate(vals):
        if not math.isfinite(v):
            if j not in nan_ok:
                return f"non-finite value in column {j + 2}"
            vals[j] = np.nan
    vals.extend([np.nan] * (width - len(fields)))
    t_out.append(t_ns)
    v_out.append(vals)
    return ""


def _increasing_subsequence(t: np.ndarray) -> np.ndarray:
    """Mask of one longest strictly increasing subsequence of distinct stamps ``t``."""
    tails: list[int] = []  # stamp at the end of the best run of each length
    tail_idx: list[int] = []
    prev = np.full(len(t), -1, dtype=np.int64)
    for i, v in enumerate(t.tolist()):
        k = bisect.bisect_left(tails, v)
        if k == len(tails):
            tails.append(v)
            tail_idx.append(i)
        else:
            tails[k] = v
            tail_idx[k] = i
        prev[i] = tail_idx[k - 1] if k else -1
    keep = np.zeros(len(t), dtype=bool)
    i = tail_idx[-1] if tail_idx else -1
    while i >= 0:
        keep[i] = True
        i = int(prev[i])
    return keep


def finish(table: Table, stream: str, max_bad_fraction: float = MAX_BAD_FRACTION) -> Table:
    """Drop duplicate and out-of-order rows, apply the policy, log the counts (module docstring)."""
    rep = table.report
    t = table.t_ns
    _, first = np.unique(t, return_index=True)
    dup = np.ones(len(t), dtype=bool)
    dup[first] = False
    if dup.any():
        rep.duplicate += int(dup.sum())
        rep.note(int(table.line_no[np.argmax(dup)]), f"duplicate timestamp {int(t[np.argmax(dup)])}")
    keep = ~dup
    if keep.sum() > 1 and (np.diff(t[keep]) <= 0).any():
        order_ok = _increasing_subsequence(t[keep])
        back_idx = np.flatnonzero(keep)[~order_ok]
        rep.backwards += len(back_idx)
        rep.note(int(table.line_no[back_idx[0]]), f"timestamp {int(t[back_idx[0]])} out of order")
        keep[back_idx] = False
    rep.used = int(keep.sum())
    out = Table(table.path, table.header, table.units, table.comments, t[keep], table.values[keep],
                table.line_no[keep], rep)
    check_report(rep, table.path, stream, max_bad_fraction)
    return out


def check_report(rep: ReadReport, source: object, stream: str,
                 max_bad_fraction: float = MAX_BAD_FRACTION) -> None:
    """Raise when the stream is unusable by the policy; log a warning when rows were dropped."""
    if rep.rows == 0:
        raise InputError(f"{source}: no data rows ({stream})")
    bad = rep.malformed + rep.backwards
    if rep.used == 0 or bad > max_bad_fraction * rep.rows:
        raise InputError(f"{source}: {bad} of {rep.rows} rows unusable ({stream}, more than "
                         f"{max_bad_fraction:.0%}); first problem at {rep.first_problem or 'no row'}")
    if rep.used != rep.rows or rep.gaps:
        log.warning("%s (%s): %d rows, %d used, %d malformed, %d duplicate, %d backwards, %d gaps; "
                    "first problem at %s", source, stream, rep.rows, rep.used, rep.malformed,
                    rep.duplicate, rep.backwards, rep.gaps, rep.first_problem)
