"""The table reader's clean-file path (io/table_arrow.py) against its row-by-row path: the same
stamps, values and line numbers on whatever the lines hold, or no answer (and then the rows are
read one by one); and the real recordings' files read the same both ways."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from uavpose.io import table as table_module
from uavpose.io.table import read_table
from uavpose.io.table_arrow import parse_clean_rows

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data"

doubles = st.floats(allow_nan=True, allow_infinity=True, width=64)
FORMATS = (repr, "{:.10g}".format, "{:.17g}".format, "{:e}".format, lambda v: f" {v!r}", lambda v: f"{v!r} ")
junk = st.sampled_from(["", "nan", "NaN", "inf", "-Infinity", "1_000", "NULL", "N/A", '"1.5"', "0x1p3", "1e400",
                        "1.5.2", "+.5", "1e", "  ", "١٢", "-0", "1,5"])


def _row_by_row(path: Path, **kw):
    original = table_module.parse_clean_rows
    table_module.parse_clean_rows = lambda *a, **k: None
    try:
        return read_table(path, **kw)
    finally:
        table_module.parse_clean_rows = original


def _same(a, b) -> None:
    np.testing.assert_array_equal(a.t_ns, b.t_ns)
    np.testing.assert_array_equal(a.values, b.values)  # NaN where NaN, bit for bit otherwise (-0.0 included)
    assert np.array_equal(np.signbit(a.values), np.signbit(b.values))
    np.testing.assert_array_equal(a.line_no, b.line_no)
    assert (a.header, a.report.malformed, a.report.rows) == (b.header, b.report.malformed, b.report.rows)


@settings(max_examples=150, deadline=None)
@given(rows=st.lists(st.tuples(st.integers(0, 2**63 + 5), st.lists(st.one_of(doubles.map(lambda v: (v, None)),
                                                                              junk.map(lambda j: (None, j))),
                                                                    min_size=2, max_size=4),
                               st.integers(0, len(FORMATS) - 1)), min_size=1, max_size=12),
       sep=st.sampled_from([",", None]), unit=st.sampled_from(["ns", "s"]), nan_ok=st.booleans())
def test_the_same_as_row_by_row_or_no_answer(tmp_path_factory, rows, sep, unit, nan_ok) -> None:
    fmt_sep = "," if sep == "," else " "
    lines = []
    for t, vals, f in rows:
        stamp = str(t) if unit == "ns" else f"{t // 10**9}.{t % 10**9:09d}"
        fields = [stamp] + [FORMATS[f](v) if j is None else j for v, j in vals]
        lines.append(fmt_sep.join(fields))
    path = tmp_path_factory.mktemp("t") / "data.txt"
    path.write_text("#t,a,b\n" + "\n".join(lines) + "\n")
    width = 1 + len(rows[0][1])
    kw = dict(ncols=width, sep=sep, time_unit=unit, nan_ok=(0,) if nan_ok else ())
    _same(read_table(path, **kw), _row_by_row(path, **kw))


@pytest.mark.parametrize("rel, kw", [("euroc_V1_01/mav0/imu0/data.csv", dict(ncols=7)),
                                     ("euroc_V1_01/peers/orbslam2_stereo.tum", dict(ncols=8, sep=None, time_unit="s"))])
def test_real_files_read_the_same_both_ways(rel: str, kw: dict) -> None:
    path = DATA / rel
    if not path.exists():
        pytest.skip(f"real data {path} absent")
    fast = read_table(path, **kw)
    assert parse_clean_rows(["1 2", "3 4"], 2, None, "ns", ()) is not None  # the fast path is on here
    _same(fast, _row_by_row(path, **kw))


@pytest.mark.parametrize("fmt", [repr, "{:.10g}".format, "{:.17g}".format])
def test_clean_doubles_take_the_fast_path_and_read_exactly(tmp_path, fmt) -> None:
    rng = np.random.default_rng(7)
    v = np.concatenate([rng.normal(0, 1, 300), rng.normal(0, 1e-300, 50), rng.normal(0, 1e300, 50), [-0.0, 5e-324]])
    v = v.reshape(-1, 2)
    texts = [f"{1403715273262142976 + 5_000_000 * k},{fmt(a)},{fmt(b)}" for k, (a, b) in enumerate(v.tolist())]
    fast = parse_clean_rows(texts, 3, ",", "ns", ())
    assert fast is not None
    np.testing.assert_array_equal(fast[1], np.array([[float(s) for s in t.split(",")[1:]] for t in texts]))
    assert fast[0][-1] == 1403715273262142976 + 5_000_000 * (len(texts) - 1)
    path = tmp_path / "d.csv"
    path.write_text("\n".join(texts))
    _same(read_table(path, ncols=3), _row_by_row(path, ncols=3))
