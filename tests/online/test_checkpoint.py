"""uavpose.online.checkpoint: a copy that shares values and log records, copies everything
mutable, keeps aliases, and falls back to deepcopy for objects with their own copy hooks."""

from __future__ import annotations

import copy
from dataclasses import dataclass, field

import numpy as np

from uavpose.config import Config
from uavpose.online.checkpoint import Snapshots, is_value, snapshot


@dataclass(frozen=True)
class Record:
    t_s: float
    r: np.ndarray


@dataclass(frozen=True)
class Holder:  # frozen, but holding a mutable list: not a value
    items: list


@dataclass
class Frame:  # mutable, flat
    t_s: float
    p: np.ndarray
    h: float | None = None


class Hooked:
    def __init__(self) -> None:
        self.copies = 0

    def __deepcopy__(self, memo):
        new = Hooked()
        new.copies = self.copies + 1
        return new


@dataclass
class State:
    cfg: Config
    P: np.ndarray
    log: list = field(default_factory=list)
    frames: list = field(default_factory=list)
    by_name: dict = field(default_factory=dict)
    holder: Holder | None = None
    hooked: Hooked = field(default_factory=Hooked)


def _state() -> State:
    s = State(Config(), np.eye(3))
    s.log += [Record(float(i), np.full(2, i)) for i in range(100)]
    s.frames += [Frame(0.0, np.zeros(3)), Frame(1.0, np.ones(3))]
    s.by_name["frame"] = s.frames[1]  # an alias
    s.by_name["P"] = s.P
    s.holder = Holder([1, 2])
    return s


def test_values_and_log_records_are_shared_the_rest_copied():
    s = _state()
    c = snapshot(s)
    assert c.cfg is s.cfg and is_value(s.cfg)
    assert c.log is not s.log and c.log == s.log and all(a is b for a, b in zip(c.log, s.log))
    assert c.P is not s.P and np.array_equal(c.P, s.P)
    assert c.frames[0] is not s.frames[0] and c.frames[0].p is not s.frames[0].p
    assert c.holder is not s.holder and c.holder.items is not s.holder.items and not is_value(s.holder)
    assert c.hooked.copies == 1  # its own __deepcopy__


def test_aliases_are_kept():
    c = snapshot(_state())
    assert c.by_name["frame"] is c.frames[1] and c.by_name["P"] is c.P


def test_changing_the_copy_leaves_the_original():
    s = _state()
    want = copy.deepcopy(s)
    c = Snapshots().copy(s)
    c.P[0, 0] = 7.0
    c.log.append(Record(-1.0, np.zeros(2)))
    c.frames[0].h = 3.0
    c.frames[1].p[:] = 9.0
    c.holder.items.append(3)
    c.by_name["new"] = 1
    assert np.array_equal(s.P, want.P) and len(s.log) == len(want.log) and s.frames[0].h is None
    assert np.array_equal(s.frames[1].p, want.frames[1].p) and s.holder.items == [1, 2] and "new" not in s.by_name


def test_copies_of_copies_stay_apart():
    snaps, s = Snapshots(), _state()
    a = snaps.copy(s)
    b = snaps.copy(a)
    b.frames[0].h = 1.0
    b.P[1, 1] = 5.0
    assert a.frames[0].h is None and a.P[1, 1] == 1.0 and s.P[1, 1] == 1.0
