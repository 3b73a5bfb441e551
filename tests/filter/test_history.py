"""The append-only log (filter/history.py): a list's reading, and copies that share the records
and full chunks but never see each other's later records."""

from __future__ import annotations

import copy

import pytest
from hypothesis import given, strategies as st

from uavpose.filter.history import CHUNK, History
from uavpose.online.checkpoint import snapshot


@given(st.integers(0, 3 * CHUNK + 5), st.integers(-4 * CHUNK, 4 * CHUNK))
def test_reads_as_the_list_of_its_records(n: int, i: int) -> None:
    records = [(float(k), k) for k in range(n)]
    h = History(records)
    assert len(h) == n and list(h) == records and bool(h) == bool(records)
    assert h[i] == records[i] if -n <= i < n else pytest.raises(IndexError, h.__getitem__, i)
    assert h[-3:] == records[-3:] and h[5:CHUNK + 9:7] == records[5:CHUNK + 9:7]


def test_pop_takes_the_last_record_back_across_a_chunk() -> None:
    h = History(range(CHUNK + 1))
    assert [h.pop(), h.pop()] == [CHUNK, CHUNK - 1] and len(h) == CHUNK - 1 and list(h) == list(range(CHUNK - 1))
    h.append("x")
    assert h[-1] == "x" and len(h) == CHUNK
    with pytest.raises(IndexError):
        History().pop()


@pytest.mark.parametrize("copier", [copy.copy, copy.deepcopy, snapshot])
def test_a_copy_shares_records_and_chunks_and_grows_apart(copier) -> None:
    """The streaming estimator's checkpoints: a copy taken at n records keeps those n whatever the
    original appends or pops after, and the original never sees the copy's records."""
    rec = [object() for _ in range(2 * CHUNK + 10)]
    h = History(rec)
    c = copier(h)
    assert list(c) == rec and all(a is b for a, b in zip(c, h))  # the records themselves, not copies
    h.append("later")
    h.pop()
    h.pop()
    c.append("own")
    assert list(c) == rec + ["own"] and list(h) == rec[:-1]
