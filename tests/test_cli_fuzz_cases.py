"""The cases of the CLI fuzz suite (``test_cli_fuzz.py``): argv drawn from each subcommand's own
options, read off the parser as ``uavpose.cli.build_parser`` builds it, so a new option is fuzzed
without a change here; and a test that the reading misses no option the help lists.

Paths are relative to a case's work folder ``ROOT/cases/caseN/work`` (the cwd of a case):
``../../../inputs/...`` are the shared inputs, ``@/`` the work folder as an absolute path.
"""

from __future__ import annotations

import argparse
import functools
import re
from dataclasses import dataclass

from hypothesis import strategies as st

from test_cli_fuzz_oracle import NO_CONFIG, ConfigCase, config_cases
from uavpose import cli

# ---------------------------------------------------------------- the parser, read off


class RecordingParser(argparse.ArgumentParser):
    """An ArgumentParser that keeps what is added to it (public argparse only): its actions,
    those of its mutually exclusive groups, and its subparsers."""

    def __init__(self, *args, **kwargs) -> None:
        self.recorded: list[argparse.Action] = []
        self.exclusive: list[list[argparse.Action]] = []
        self.commands: dict[str, RecordingParser] = {}
        super().__init__(*args, **kwargs)

    def add_argument(self, *args, **kwargs) -> argparse.Action:
        action = super().add_argument(*args, **kwargs)
        self.recorded.append(action)
        return action

    def add_mutually_exclusive_group(self, **kwargs):
        group = super().add_mutually_exclusive_group(**kwargs)
        members: list[argparse.Action] = []
        self.exclusive.append(members)
        add = group.add_argument

        def add_and_record(*a, **kw):
            action = add(*a, **kw)
            self.recorded.append(action)
            members.append(action)
            return action

        group.add_argument = add_and_record
        return group

    def add_subparsers(self, **kwargs):
        action = super().add_subparsers(**kwargs)
        self.commands = action.choices
        return action


def _read_parser() -> tuple[list[argparse.Action], dict[str, list[argparse.Action]], dict]:
    top = cli.build_parser(RecordingParser)
    return (top.recorded, {name: p.recorded for name, p in top.commands.items()},
            {name: p.exclusive for name, p in top.commands.items()})


TOP_ACTIONS, COMMAND_ACTIONS, RECORDED_GROUPS = _read_parser()


def command_actions() -> tuple[list[argparse.Action], dict[str, list[argparse.Action]]]:
    """The top-level options and each subcommand's actions, as ``cli.build_parser`` adds them."""
    return TOP_ACTIONS, COMMAND_ACTIONS


# ---------------------------------------------------------------- values


NUMBERS = ["0", "-1", "1", "0.5", "2", "3", "1e308", "1e309", "-1e-320", "nan", "inf", "-inf", "NaN", "Infinity",
           "1e3", "abc", "", " ", "0x10", "1_0", "--", "1,5", "٣"]
INPUT_PATHS = ["inputs/rec", "inputs/rec/mav0", "inputs/rec/mav0/imu0/data.csv", "inputs/rec/mav0/range0",
               "inputs/rec/mav0/range0/data.csv", "inputs/rec/mav0/cam0/sensor.yaml", "inputs/frames",
               "inputs/frames/1000000000000000000.png", "inputs/traj.tum", "inputs/times.txt", "inputs/calib.txt",
               "inputs/plain.txt", "inputs/binary.bin", "inputs/empty.txt", "inputs", "inputs/good.yaml",
               "inputs/plain.txt/under", "inputs/rec/mav0/imu0"]  # each one refused as an --out
# In the case's work folder (test_cli_fuzz._prepare makes stranger/, ours/, afile, emptydir/,
# locked/ and case.yaml); "@/": the work folder as an absolute path; 300 characters: too long a name.
CASE_PATHS = ["out", "new/deeper/out", ".", "", "..", "case.yaml", "stranger", "ours", "afile", "afile/out",
              "missing.tum", "x" * 300, "out/" + "y" * 300 + "/z", "~nobody/out", "sp ace/out", "caf\udce9/out", "@/out",
              "@/stranger/out", "result.json", "ours/result.json", "emptydir", "locked/out", "locked/r.json"]
TEXT = ["", " ", "-", "--", "x", "paper-outdoor", "short-flight", "0-9", "\t", "é", "\udcff", "a" * 500]


def path_values() -> st.SearchStrategy[str]:
    """Paths relative to the case's work folder (its cwd): the shared inputs, the case's own paths,
    and text that is hardly a path."""
    inputs = st.sampled_from(INPUT_PATHS).map(lambda p: "../../../" + p)
    return st.one_of(inputs, st.sampled_from(CASE_PATHS), st.sampled_from(TEXT))


def number_values() -> st.SearchStrategy[str]:
    finite = st.floats(allow_nan=False, allow_infinity=False).map(repr)
    return st.one_of(st.sampled_from(NUMBERS), finite, st.integers(-10**6, 10**6).map(str),
                     st.floats(0.0, 10.0).map(lambda v: f"{v:.3g}"))


def seed_values() -> st.SearchStrategy[str]:
    bad = st.integers(-5, -1).map(str) | st.sampled_from(["-0", "+3", " 4", "1e3", "2**70", "9" * 30, "9" * 5000, "",
                                                           "x", "nan"])
    return mostly(st.integers(0, 10**6).map(str), bad, 5)


def seeds_values() -> st.SearchStrategy[str]:
    n = st.one_of(st.integers(-3, 30).map(str), st.sampled_from(["", "x", "9" * 25, "-"]))
    return st.one_of(st.tuples(n, n).map("-".join), n, st.sampled_from(["0--1", "1-2-3", "3-1"]))


IN = "../../../inputs/"
CONFIG_NAME = "case.yaml"  # the case's config file, written into its work folder
# Values that pass an option's own checks, by dest (and command): drawn two times in three, so that
# many cases get through to the work. An option not named here gets the generic values alone.
GOOD = {"input": {"run": [IN + "rec"], "augment": [IN + "rec"], "vo": [IN + "frames"]},
        "est": [IN + "traj.tum"], "gt": [IN + "traj.tum"], "vo": [IN + "traj.tum"], "range": [IN + "rec/mav0/range0"],
        "calib": [IN + "rec"], "camera": {"vo": [IN + "rec/mav0/cam0/sensor.yaml", IN + "calib.txt"], "eval": [IN + "rec"]},
        "times": [IN + "times.txt"], "out": ["out", "@/out", "new/deeper/out", "caf\udce9/out"], "json": ["result.json"],
        "run_dir": ["ours"], "scenario": ["short-flight", "paper-outdoor"], "labels": ["a"],
        "align_window": ["0", "2", "0.5", "1.5"], "max_gap": ["0.01", "0.1"], "offset": ["0", "0.05"],
        "intrinsics": ["30", "30", "16", "12"], "declination": ["0", "-3.5", "12"],
        "log": {"export-reference": [IN + "traj.tum"], "live": ["session.tlog", "logs/session.tlog"]},
        "spec": [IN + "batch.yaml"], "workers": ["1", "2"], "engine": ["auto", "process"],
        "address": ["auto"], "topic": ["/imu0=imu", "/odom=vo"], "skip_topic": ["/cam0"], "mavlink": ["udpin:127.0.0.1:14540", "/dev/ttyACM0,921600"], "vo_in": ["udpin:127.0.0.1:14541"],
        "to": ["udpout:127.0.0.1:14540"], "vo_to": ["udpout:127.0.0.1:14541"],
        "recording": [IN + "rec", "sim:short-flight", "sim:short-flight:3"], "speed": ["1", "10"],
        "loss": ["0", "0.05"], "duplicate": ["0.01"], "reorder": ["0.05"], "rate": ["50", "30"], "lag": ["0.1", "0"],
        "idle_exit": ["1"], "duration": ["2"], "vo_loss": ["1", "2"], "record": ["back.tlog"], "system": ["1", "2"],
        "linger": ["0.5"]}  # export-reference reads the log (not a ULog: the reader refuses it) after its checks
# Values of an option by its dest (strings, paths and numbers otherwise chosen by its form).
BY_DEST = {"seed": seed_values, "seeds": seeds_values, "scenario": lambda: st.sampled_from(TEXT),
           "labels": lambda: st.sampled_from(TEXT)}


def mostly(usual: st.SearchStrategy, other: st.SearchStrategy, one_in: int = 3) -> st.SearchStrategy:
    """``other`` one time in ``one_in``, else ``usual``."""
    return st.one_of(*[usual] * (one_in - 1), other)


@functools.cache
def rarely(one_in: int) -> st.SearchStrategy[bool]:
    """True one time in ``one_in``."""
    return st.sampled_from([False] * (one_in - 1) + [True])


def generic_values(action: argparse.Action) -> st.SearchStrategy[str]:
    if action.dest in BY_DEST:
        return BY_DEST[action.dest]()
    if action.choices:
        return mostly(st.sampled_from(sorted(map(str, action.choices))), st.sampled_from(TEXT))
    if action.type is float:
        return number_values()
    return path_values()


def values_for(command: str, action: argparse.Action) -> st.SearchStrategy[str]:
    """One value of ``action``: a good one (GOOD) two times in three, else its choices (and
    others), a number, or a path or text."""
    good = GOOD.get(action.dest)
    good = good.get(command) if isinstance(good, dict) else good
    generic = generic_values(action)
    return mostly(st.sampled_from(good), generic) if good else generic


@functools.cache
def action_argv(command: str, action: argparse.Action) -> st.SearchStrategy[list[str]]:
    """The words of ``action`` on the command line (its option string, if any, and its values);
    one time in ten a value too few or too many. Built once per action (hypothesis builds fast
    what it has built before)."""
    if action.nargs == 0:
        return st.just([action.option_strings[-1]])
    one = values_for(command, action)
    if action.dest == "config":
        one = st.one_of(st.just(CONFIG_NAME), one)
    if isinstance(action.nargs, int):
        n = action.nargs
        words = mostly(st.lists(one, min_size=n, max_size=n), st.lists(one, min_size=n - 1, max_size=n + 1), 10)
    elif action.nargs in ("+", "*"):
        words = st.lists(one, min_size=0 if action.nargs == "*" else 1, max_size=9)
    else:
        words = one.map(lambda v: [v])
    return words.map(lambda w: action.option_strings[-1:] + w)


@dataclass
class Case:
    command: str
    argv: list[str]
    config: ConfigCase


@functools.cache
def permutations(n: int) -> st.SearchStrategy[list[int]]:
    return st.permutations(range(n))


@functools.cache
def subsets(n: int) -> st.SearchStrategy[int]:
    return st.integers(0, 2**n - 1)


COMMANDS = st.sampled_from(sorted(COMMAND_ACTIONS))
ODD_FLAGS = st.sampled_from(["--bogus", "-h", "--help", "-x"])


@st.composite
def cli_cases(draw) -> Case:
    """A command and its argv: each option present one time in four (a required one seldom missing), in
    any order, seldom two of a mutually exclusive group; now and then a flag that does not exist,
    ``-h``, no positionals, no subcommand."""
    top, commands = command_actions()
    name = draw(COMMANDS)
    config = draw(config_cases()) if any(a.dest == "config" for a in commands[name]) else NO_CONFIG
    options = [a for a in commands[name] if a.option_strings and a.dest != "help"]
    present = draw(subsets(len(options))) & draw(subsets(len(options)))  # each one time in four
    drop_required = draw(rarely(20))
    picked = [a for i, a in enumerate(options) if (not drop_required if a.required else present >> i & 1)]
    for group in RECORDED_GROUPS.get(name, []):
        if sum(a in picked for a in group) > 1 and not draw(rarely(5)):
            picked = [a for a in picked if a not in group[1:]]
    words = [draw(action_argv(name, a)) for a in picked]
    words = [words[i] for i in draw(permutations(len(words)))]
    if draw(rarely(50)):
        words.append([draw(ODD_FLAGS)])
    positionals = [] if draw(rarely(30)) else [a for a in commands[name] if not a.option_strings]
    argv = [w for a in positionals for w in draw(action_argv(name, a))]
    pre = [a.option_strings[-1] for a in top if a.nargs == 0 and a.dest != "help" and draw(st.booleans())]  # -v
    if draw(rarely(100)):  # no subcommand at all
        return Case(name, pre + [w for ws in words for w in ws], config)
    return Case(name, pre + [name] + argv + [w for ws in words for w in ws], config)


def test_the_parser_reading_finds_every_subcommand_and_option_the_help_lists():
    top = cli.build_parser(RecordingParser)
    listed = re.search(r"\{([a-z,-]+)\}", top.format_usage()).group(1).split(",")
    assert sorted(listed) == sorted(COMMAND_ACTIONS) and listed
    for name, parser in top.commands.items():
        in_help = set(re.findall(r"(?<![\w-])(--?[a-z][a-z-]*)", parser.format_help()))
        recorded = {s for a in COMMAND_ACTIONS[name] for s in a.option_strings}
        assert in_help == recorded, name
        unknown = [a.dest for a in COMMAND_ACTIONS[name] if not (a.dest in GOOD or a.dest in BY_DEST or a.nargs == 0
                                                                 or a.choices or a.dest in ("help", "config"))]
        assert unknown == [], f"{name}: give a new option valid values in GOOD, so that cases pass it"
