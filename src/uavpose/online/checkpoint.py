"""A generic copy of an estimator's mutable state, for the rewind of the streaming estimator
(docs/design.md 8.1).

:class:`Snapshots` copies an object graph as :func:`copy.deepcopy` would, told what it need not
copy: values, which are immutable by the code's convention, are shared between the original and
the copy, and so are the records of a log. It knows no field of any estimator class: what it
shares it finds by type.

- A value: a number, a string, None, a tuple of values, or a frozen dataclass whose attributes
  are values or numpy arrays (the code never changes a frozen record's array in place; a
  ``Config``, a ``Calibration``, an ``Innovation``, a ``VoAnchor``). Shared as it is.
- A log: a list whose first and last items are values (the innovation records, the scale log).
  Copied as a new list of the same records: ``list(log)``, a copy of pointers, not a deep copy of
  thousands of records (measured: ``benchmarks/online_buffer.py``).
- Anything else is copied: a numpy array, a list, dict, tuple or set item by item, an object
  without copy or pickle hooks attribute by attribute, the rest by :func:`copy.deepcopy`; so the
  copy and the original never share mutable state. Aliases are kept: an object reached twice
  is copied once (the alignment's filter is the estimator's).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any, TypeVar

import numpy as np

T = TypeVar("T")

_SCALARS = (int, float, complex, str, bytes, bool, type(None), np.generic)


class Snapshots:
    """Takes copies (module docstring), remembering from one copy to the next which objects are
    values (a config tree is looked at once, not at every copy) and which classes are plain; it
    forgets the objects after ``remember`` of them (the states replaced since)."""

    def __init__(self, remember: int = 5000) -> None:
        self.remember = remember
        self.known: dict[int, tuple[Any, bool]] = {}  # id -> (the object, kept alive so its id stays its own; value?)
        self.plain: dict[type, bool] = {}
        self.memo: dict[int, Any] = {}

    def copy(self, obj: T) -> T:
        if len(self.known) > self.remember:
            self.known = {}
        self.memo = {}
        try:
            return self._copy(obj)
        finally:
            self.memo = {}

    def _copy(self, o: Any) -> Any:
        if isinstance(o, _SCALARS):
            return o
        memo = self.memo
        new = memo.get(id(o), memo)
        if new is not memo:
            return new
        cls = type(o)
        if cls is np.ndarray:
            new = memo[id(o)] = o.copy()
        elif is_value(o, self.known):
            new = memo[id(o)] = o
        elif cls is list:
            if o and is_value(o[0], self.known) and is_value(o[-1], self.known):
                new = memo[id(o)] = list(o)
            else:
                new = memo[id(o)] = []
                new.extend(self._copy(v) for v in o)
        elif cls is dict:
            new = memo[id(o)] = {}
            new.update((k, self._copy(v)) for k, v in o.items())
        elif cls is tuple:
            new = memo[id(o)] = tuple(self._copy(v) for v in o)
        elif self._plain(cls) and not callable(o):
            new = memo[id(o)] = object.__new__(cls)
            new.__dict__.update((k, self._copy(v)) for k, v in vars(o).items())
        else:
            new = copy.deepcopy(o, memo)
        return new

    def _plain(self, cls: type) -> bool:
        """A class whose instances deepcopy would copy through their ``__dict__`` alone (no copy
        or pickle hooks, no slots)."""
        found = self.plain.get(cls)
        if found is None:
            found = self.plain[cls] = (
                "__dict__" in dir(cls) and not hasattr(cls, "__slots__") and not hasattr(cls, "__deepcopy__")
                and not hasattr(cls, "__setstate__") and cls.__reduce_ex__ is object.__reduce_ex__
                and cls.__reduce__ is object.__reduce__
                and getattr(cls, "__getstate__", None) is getattr(object, "__getstate__", None))
        return found


def snapshot(obj: T) -> T:
    """A copy of ``obj`` that shares no mutable state with it (module docstring)."""
    return Snapshots().copy(obj)


def _frozen_dataclass(o: Any) -> bool:
    return dataclasses.is_dataclass(o) and not isinstance(o, type) and type(o).__dataclass_params__.frozen


def _attributes(o: Any) -> list[Any]:
    if hasattr(o, "__dict__"):
        return list(vars(o).values())
    return [getattr(o, f.name) for f in dataclasses.fields(o)]


def is_value(o: Any, known: dict[int, tuple[Any, bool]] | None = None) -> bool:
    """Whether ``o`` is immutable by the code's convention (module docstring); ``known``: the
    values found before (only values are remembered: a mutable object is never kept alive)."""
    if isinstance(o, _SCALARS):
        return True
    if not isinstance(o, (tuple, frozenset)) and not _frozen_dataclass(o):
        return False
    known = {} if known is None else known
    hit = known.get(id(o))
    if hit is not None:
        return hit[1]
    known[id(o)] = (o, False)  # a cycle is not a value
    if isinstance(o, (tuple, frozenset)):
        found = all(is_value(v, known) for v in o)
    else:
        found = all(isinstance(v, np.ndarray) or is_value(v, known) for v in _attributes(o))
    if found:
        known[id(o)] = (o, True)
    else:
        del known[id(o)]
    return found
