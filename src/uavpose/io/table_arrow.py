"""The clean-file path of :func:`uavpose.io.table.read_table`: every data line parsed at once by
pyarrow's CSV reader, or None whenever a line is not plainly well formed, and then the rows are
parsed one by one as before (with the row numbers and problems the reader reports).

The values are those of the row-by-row path: pyarrow's float parser rounds correctly, as Python's
``float()`` does (tests/io/test_table_arrow.py: random doubles as repr and as %.10g, and the real
files); anything it reads differently from ``float()`` or would fill in for itself (an empty
field, a quoted one, a "NULL", a space beside a value, a row of another width) makes it fail and
so falls back. The stamps stay exact integers: ``ns`` as an int64 column, ``s`` by the reader's
own exact decimal parse.
"""

from __future__ import annotations

import io

import numpy as np

from .stamps import MAX_ABS_NS, stamp_ns

def _stamps_ns(col, time_unit: str) -> np.ndarray | None:
    """int64 ns of the stamp column (strings), exactly; None if any is not plain (the caller falls back)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    texts = col.to_pylist()
    if time_unit == "ns":
        if not all(t.isascii() and t.isdigit() for t in texts):
            return None
        try:
            t_ns = pc.cast(col, pa.int64()).to_numpy(zero_copy_only=False)
        except (pa.ArrowInvalid, OverflowError):  # beyond int64
            return None
    elif time_unit == "s":
        try:
            t_ns = np.array([stamp_ns(t, "s") for t in texts], dtype=np.int64)
        except (ValueError, ArithmeticError):
            return None
    else:
        return None
    return t_ns if np.all(np.abs(t_ns) <= MAX_ABS_NS) else None


def parse_clean_rows(texts: list[str], width: int, sep: str | None, time_unit: str,
                     nan_ok: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray] | None:
    """(t_ns, values) of the stripped data lines ``texts``, each of exactly ``width`` fields split
    by ``sep`` (None: one space), every value finite where it must be (NaN stored for a non-finite
    one in a ``nan_ok`` column); None when any line is not so."""
    if not texts or width < 2 or (sep is not None and len(sep) != 1):
        return None
    import pyarrow as pa
    import pyarrow.csv as pa_csv

    names = [f"c{k}" for k in range(width)]
    try:
        table = pa_csv.read_csv(
            io.BytesIO("\n".join(texts).encode("utf-8")),
            read_options=pa_csv.ReadOptions(column_names=names, use_threads=False),
            parse_options=pa_csv.ParseOptions(delimiter=sep or " ", quote_char=False, escape_char=False,
                                              newlines_in_values=False, ignore_empty_lines=False),
            convert_options=pa_csv.ConvertOptions(
                column_types={n: pa.string() if k == 0 else pa.float64() for k, n in enumerate(names)},
                null_values=[], strings_can_be_null=False, quoted_strings_can_be_null=False))
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError, UnicodeError):
        return None
    if table.num_rows != len(texts) or any(table.column(n).null_count for n in names):
        return None
    t_ns = _stamps_ns(table.column(0), time_unit)
    if t_ns is None:
        return None
    values = np.column_stack([table.column(n).to_numpy() for n in names[1:]]).astype(float, copy=False)
    finite = np.isfinite(values)
    strict = np.setdiff1d(np.arange(width - 1), np.array(nan_ok, dtype=int))
    if not finite[:, strict].all():
        return None
    values[~finite] = np.nan  # inf in a nan_ok column is stored as NaN, as row by row
    return t_ns, values
