"""Exact integer nanoseconds from the decimal stamps of text files (the table reader's, in
both its paths: :mod:`uavpose.io.table`, :mod:`uavpose.io.table_arrow`)."""

from __future__ import annotations

from decimal import Decimal

MAX_ABS_NS = 2**62  # stamps beyond this (~146 years) are corrupt [ns]


def parse_ns(text: str, time_unit: str) -> int:
    """Exact int64 nanoseconds from a decimal string in ``ns`` or ``s`` (``1.5e-01`` accepted)."""
    text = text.strip()
    if time_unit == "ns" and text.lstrip("-").isdigit():
        value = int(text)
    else:
        d = Decimal(text)
        if not d.is_finite():
            raise ValueError(f"non-finite time {text!r}")
        if d.adjusted() > 30:  # before int(): '1e58555392' (one flipped byte) has 58 million digits, minutes to make
            raise ValueError(f"time {text!r} out of range")
        value = int((d * 1_000_000_000 if time_unit == "s" else d).to_integral_value())
    if abs(value) > MAX_ABS_NS:
        raise ValueError(f"time {text!r} out of range")
    return value


def stamp_ns(text: str, time_unit: str) -> int:
    """:func:`parse_ns`, with a short way for plain decimal seconds (``1403715276.762142976``:
    ASCII digits, at most 9 decimals), which is exact integer arithmetic as Decimal's is."""
    whole, dot, frac = text.partition(".")
    if (time_unit == "s" and 0 < len(whole) <= 12 and len(frac) <= 9 and whole.isascii() and whole.isdigit()
            and (frac.isascii() and frac.isdigit() if frac else not dot)):
        value = int(whole) * 1_000_000_000 + (int(frac.ljust(9, "0")) if frac else 0)
        if value <= MAX_ABS_NS:
            return value
    return parse_ns(text, time_unit)
