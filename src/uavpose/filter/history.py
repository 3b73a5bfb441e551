"""An append-only log of immutable records whose copy costs little however long it grows.

The filter's innovation records and the aiding's scale and t_d logs grow by tens of records a
second for as long as a run lasts, and the streaming estimator copies the whole estimator at
every checkpoint (:mod:`uavpose.online.checkpoint`). As plain lists, each copy was a copy of every
pointer: over an hour of flight the checkpoints' copies grew to megabytes each, and the streaming
run slowed down and its memory grew faster than its logs (measured by ``benchmarks/filter_steps.py``).

:class:`History` keeps its records in full chunks of :data:`CHUNK`, frozen as tuples and shared
by every copy, and an open tail; a copy (``copy.copy``, ``copy.deepcopy``: the records are values,
never changed once logged) copies the list of chunks and the tail only.
"""

from __future__ import annotations

from itertools import chain
from typing import Any, Generic, Iterable, Iterator, TypeVar

T = TypeVar("T")

CHUNK = 1024  # records per frozen chunk


class History(Generic[T]):
    """A sequence of records that only grows (``append``; ``pop`` takes the last one back)."""

    __slots__ = ("_chunks", "_tail")

    def __init__(self, records: Iterable[T] = (), *, parts: tuple[list[tuple[T, ...]], list[T]] | None = None) -> None:
        """``records`` appended in order; ``parts``: a copy's own (chunks, tail) lists (:meth:`__copy__`)."""
        self._chunks, self._tail = parts if parts is not None else ([], [])
        for r in records:
            self.append(r)

    def append(self, record: T) -> None:
        self._tail.append(record)
        if len(self._tail) == CHUNK:
            self._chunks.append(tuple(self._tail))
            self._tail = []

    def pop(self) -> T:
        """The last record, removed."""
        if not self._tail:
            if not self._chunks:
                raise IndexError("pop from an empty History")
            self._tail = list(self._chunks.pop())
        return self._tail.pop()

    def __len__(self) -> int:
        return CHUNK * len(self._chunks) + len(self._tail)

    def __iter__(self) -> Iterator[T]:
        return chain(chain.from_iterable(self._chunks), self._tail)

    def __getitem__(self, index: int | slice) -> Any:
        if isinstance(index, slice):
            return list(self)[index]
        n = len(self)
        k = index + n if index < 0 else index
        if not 0 <= k < n:
            raise IndexError("History index out of range")
        c, i = divmod(k, CHUNK)
        return self._chunks[c][i] if c < len(self._chunks) else self._tail[i]

    def __copy__(self) -> History[T]:
        return History(parts=(list(self._chunks), list(self._tail)))

    def __deepcopy__(self, memo: dict) -> History[T]:
        return self.__copy__()  # the records are values: shared, as the chunks are

    def __eq__(self, other: object) -> bool:
        """Equal to a History or a list of the same records (compared as a list compares them)."""
        if isinstance(other, (History, list)):
            return len(self) == len(other) and list(self) == list(other)
        return NotImplemented

    __hash__ = None  # type: ignore[assignment]  (mutable, as a list)

    def __repr__(self) -> str:
        return f"History({len(self)} records)"
