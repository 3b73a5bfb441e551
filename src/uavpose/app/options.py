"""Checks of command-line values made before any work (issue 20, item 2): each refusal is a
:class:`~uavpose.errors.UavposeError` of one line naming the option."""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

from ..errors import UavposeError

MAX_SEEDS = 10_000  # seeds in one demo call (about a day of runs): more is a typing mistake, not a study


def worker_count(text: str) -> int:
    """``--workers``: a whole number >= 1 (an argparse type: its error names the option)."""
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of workers >= 1, got {text!r}")
    return n


def seed_list(seed: int, seeds: str | None) -> list[int]:
    """The seeds of ``--seed`` or ``--seeds A-B`` (non-negative integers, A <= B, at most MAX_SEEDS)."""
    if seeds is None:
        return [seed]
    a, _, b = seeds.partition("-")
    try:
        lo, hi = int(a), int(b or a)
    except ValueError:
        lo = hi = -1
    if min(lo, hi) < 0:
        raise UavposeError(f"--seeds: expected A-B (e.g. 0-9), got {seeds!r}")
    if hi < lo:
        raise UavposeError(f"--seeds: {seeds!r} is empty")
    if hi - lo >= MAX_SEEDS:
        raise UavposeError(f"--seeds: {seeds!r} is {hi - lo + 1} seeds; at most {MAX_SEEDS} in one call")
    return list(range(lo, hi + 1))


def finite_option(flag: str, value: float, positive: bool = False) -> float:
    """``value`` of ``flag``, refused unless finite (and > 0 with ``positive``)."""
    if not math.isfinite(value) or (positive and value <= 0):
        raise UavposeError(f"{flag}: expected a finite number{' > 0' if positive else ''}, got {value}")
    return value


def check_output_file(flag: str, path: str, inputs: list[str]) -> Path:
    """An output file ``path``, refused when it is empty, an input or inside an input folder, a
    folder, or its folder is missing or not writable."""
    p = Path(path)
    if not path:
        raise UavposeError(f"{flag}: an empty path")
    real = Path(os.path.realpath(p))
    for i in inputs:
        real_in = Path(os.path.realpath(i))
        if real == real_in or real_in in real.parents:
            raise UavposeError(f"{flag} {path}: {'is' if real == real_in else 'lies inside'} the input {i}; "
                               "choose a file outside the inputs")
    if p.is_dir():
        raise UavposeError(f"{flag} {path}: is a folder, not a file")
    folder = p.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise UavposeError(f"{flag} {path}: {folder} is not a writable folder")
    return p


TOPIC_ROLES = ("imu", "mag", "range", "vo", "truth", "images")


def add_topic_arguments(parser) -> None:
    """``--topic NAME=ROLE`` and ``--skip-topic NAME`` (repeatable) on a subcommand that reads a bag or ULog."""
    parser.add_argument("--topic", action="append", default=[], metavar="NAME=ROLE",
                        help=f"use topic NAME for ROLE ({', '.join(TOPIC_ROLES)}) in a ROS bag or ULog (repeatable)")
    parser.add_argument("--skip-topic", action="append", default=[], metavar="NAME",
                        help="leave topic NAME of a ROS bag or ULog out (repeatable)")


def topic_choices(topic: list[str] | None, skip_topic: list[str] | None) -> dict:
    """``{"topics": {role: name}, "skip_topics": (name, ...)}`` from the flags' values, refused in one
    line naming the flag: not NAME=ROLE, an unknown role, a role or a name given twice, a name both
    used and skipped."""
    topics: dict[str, str] = {}
    for spec in topic or []:
        name, sep, role = spec.rpartition("=")
        if not sep or not name or not role:
            raise UavposeError(f"--topic {spec!r}: expected NAME=ROLE, e.g. /imu0=imu")
        if role not in TOPIC_ROLES:
            raise UavposeError(f"--topic {spec!r}: unknown role {role!r}; one of {', '.join(TOPIC_ROLES)}")
        if role in topics:
            raise UavposeError(f"--topic {spec!r}: role {role} already given topic {topics[role]!r}")
        if name in topics.values():
            raise UavposeError(f"--topic {spec!r}: topic {name!r} already has a role")
        topics[role] = name
    skip = tuple(dict.fromkeys(skip_topic or []))
    both = sorted(set(skip) & set(topics.values()))
    if both:
        raise UavposeError(f"--skip-topic {both[0]}: also given a role with --topic")
    if any(not s for s in skip):
        raise UavposeError("--skip-topic: an empty topic name")
    return {"topics": topics, "skip_topics": skip} if topics or skip else {}


__all__ = ["MAX_SEEDS", "TOPIC_ROLES", "add_topic_arguments", "check_output_file", "finite_option", "seed_list",
           "topic_choices"]
