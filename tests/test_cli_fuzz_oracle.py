"""The oracle of the CLI fuzz suite (``test_cli_fuzz.py``): random config files that know whether
they must be refused, and, for a case that reached the work, what its options must have been.

The oracle is written apart from the checks it judges: a config value must be refused when it is
not finite, negative (no number of the estimator's config can be), of the wrong type or length,
an unknown key, a zero sigma / noise density / random walk / rate, or a probability outside
(0, 1); an option's value by its meaning (a seed a non-negative integer, a time window finite
and ordered inside the recording, intrinsics finite with a positive focal length, ...).
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import typing
from dataclasses import dataclass
from pathlib import Path

import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from uavpose.config import Config, load_yaml
from uavpose.errors import ConfigError

RECORDING_SPAN_S = 2.495  # the fuzz recording's IMU span (500 samples at 200 Hz)
MUST_BE_POSITIVE = re.compile(r"^sigma_|noise_density$|random_walk$|rate_hz$")
MARKER = ".uavpose-output"


@dataclass(frozen=True)
class ConfigCase:
    """A config file's bytes, why it must be refused (None: it need not be), and whether every
    value in it is a default (so it must not be refused)."""

    data: bytes
    must_refuse: str | None
    all_default: bool


def _fields() -> list[tuple[str, str, typing.Any, typing.Any]]:
    out = []
    for section in dataclasses.fields(Config):
        cls = typing.get_type_hints(Config)[section.name]
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            out.append((section.name, f.name, hints[f.name], getattr(cls(), f.name)))
    return out


FIELDS = _fields()
NO_CONFIG = ConfigCase(b"", None, True)
MUTATIONS = ("default", "default", "scaled", "zero", "negative", "nan", "inf", "-inf", "string", "list", "dict",
             "null", "bool", "int", "short", "long", "huge")


def _mutated(kind: str, default: typing.Any, factor: float) -> typing.Any:
    """``default`` changed by ``kind`` (a tuple field's first element for the numeric kinds)."""
    if isinstance(default, tuple):
        if kind == "short":
            return list(default[:-1])
        if kind == "long":
            return list(default) + [default[-1]]
        return [_mutated(kind, default[0], factor)] + list(default[1:])
    table = {"default": default, "zero": 0 * default if isinstance(default, (int, float)) else "",
             "nan": math.nan, "inf": math.inf, "-inf": -math.inf, "string": "abc", "list": [1, 2], "dict": {"a": 1},
             "null": None, "huge": 1e300, "short": default, "long": default}
    if kind in table:
        return table[kind]
    if isinstance(default, bool) or isinstance(default, str):
        return {"scaled": default, "negative": -1, "bool": not default if isinstance(default, bool) else True,
                "int": 1}[kind]
    return {"scaled": type(default)(default * factor) if isinstance(default, float) else default,
            "negative": -abs(default) - 1, "bool": True, "int": int(default)}[kind]


def _why_refused(section: str, name: str, tp: typing.Any, default: typing.Any, value: typing.Any) -> str | None:
    """Why ``value`` of ``section.name`` must be refused, by the oracle's rules (module docstring)."""
    where = f"{section}.{name}"
    if isinstance(default, tuple):
        if not isinstance(value, list) or len(value) != len(default):
            return f"{where}: a list of {len(default)} expected"
        return next((w for v in value if (w := _why_refused(section, name, None, default[0], v))), None)
    if isinstance(default, bool) or isinstance(default, str):
        return None if type(value) is type(default) and (value == default or isinstance(value, bool)) else \
            f"{where}: wrong type or not one of the choices"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return f"{where}: not a number"
    if isinstance(default, int) and not isinstance(value, int):
        return f"{where}: not an integer"
    if not math.isfinite(value) or value < 0:
        return f"{where}: not finite or negative"
    if value == 0 and (MUST_BE_POSITIVE.search(name) or isinstance(default, int)):
        return f"{where}: zero"
    if "probability" in name and not 0 < value < 1:
        return f"{where}: a probability outside (0, 1)"
    return None


KINDS = st.sampled_from(["tree"] * 6 + ["unknown", "not-mapping", "bad-yaml", "latin1", "empty"])
BAD_YAML = st.sampled_from([b"a: [1, 2", b"vision: {", b"\t- x: :", b"*x"])
NOT_MAPPING = st.sampled_from([b"- 1\n", b"3\n", b"vision: 3\n", b"vision: [1]\n"])
FIELD_CHANGES = st.lists(st.tuples(st.sampled_from(FIELDS), st.sampled_from(MUTATIONS), st.floats(0.1, 10.0)),
                         max_size=4, unique_by=lambda c: c[0][:2])
UNKNOWN_SECTION = st.sampled_from(["vision", "nonsense"])


@st.composite
def config_cases(draw) -> ConfigCase:
    """A config file: a few fields of the estimator's config, each a default or changed; now and
    then an unknown key, a section that is not a mapping, bytes that are not YAML or not UTF-8."""
    kind = draw(KINDS)
    if kind == "empty":
        return ConfigCase(b"", None, True)
    if kind == "bad-yaml":
        return ConfigCase(draw(BAD_YAML), "not YAML", False)
    if kind == "not-mapping":
        return ConfigCase(draw(NOT_MAPPING), "not a mapping", False)
    tree: dict = {}
    refuse, all_default = None, True
    for (section, name, tp, default), mutation, factor in draw(FIELD_CHANGES):
        value = _mutated(mutation, default, factor)
        tree.setdefault(section, {})[name] = value
        refuse = refuse or _why_refused(section, name, tp, default, value)
        all_default = all_default and mutation == "default"
    if kind == "unknown":
        tree.setdefault(draw(UNKNOWN_SECTION), {})["no_such_key"] = 1
        refuse, all_default = refuse or "unknown key", False
    data = yaml.safe_dump(tree).encode()
    if kind == "latin1":
        data, refuse, all_default = data + "# \xb5m\n".encode("latin-1"), "not UTF-8", False
    return ConfigCase(data, refuse, all_default)


def _inside(path: str, folder: Path) -> bool:
    real = Path(os.path.realpath(path))  # as the system will open it: "~" is the shell's to expand
    return real == folder or folder in real.parents


def _finite(values) -> bool:
    return all(isinstance(v, float) and math.isfinite(v) for v in values)


def _seeds_ok(text: str) -> bool:
    a, _, b = text.partition("-")
    try:
        lo, hi = int(a), int(b or a)
    except ValueError:
        return False
    return 0 <= lo <= hi


INPUT_DESTS = ("input", "est", "gt", "vo", "range", "config", "calib", "camera", "times", "run_dir", "log", "spec")


def command_inputs(ns) -> list[str]:
    """The paths a case's options name as inputs that exist."""
    out = []
    for dest in INPUT_DESTS:
        value = getattr(ns, dest, None)
        for v in value if isinstance(value, list) else [value]:
            if isinstance(v, str) and os.path.lexists(v):
                out.append(v)
    return out


def oracle_problems(command: str, ns, config: ConfigCase, work: Path) -> list[str]:
    """What is wrong with the options of a case that reached ``command``'s work (empty: nothing).
    Call it in the case's work folder (the paths are relative to it)."""
    bad = []
    inputs = command_inputs(ns)
    if getattr(ns, "seed", None) is not None and not (isinstance(ns.seed, int) and ns.seed >= 0):
        bad.append(f"--seed {ns.seed!r}")
    if getattr(ns, "seeds", None) and not _seeds_ok(ns.seeds):
        bad.append(f"--seeds {ns.seeds!r}")
    out = getattr(ns, "out", None)
    if out is not None:
        resumes = getattr(ns, "overwrite", command == "batch")  # a batch resumes in a folder uavpose wrote
        bad += [f"--out {out!r}: {why}" for why in _out_problems(out, work, inputs, resumes)]
    if getattr(ns, "json", None) is not None and (os.path.isdir(ns.json) or not os.path.isdir(os.path.dirname(ns.json) or ".")
                                                  or not _writable(os.path.realpath(ns.json))
                                                  or any(_inside(ns.json, Path(os.path.realpath(p))) for p in inputs)):
        bad.append(f"--json {ns.json!r}: a folder, in no folder, or is or lies inside an input")
    window = getattr(ns, "align_window", None)
    if window is not None and not (_finite(window) and 0 <= window[0] < window[1] <= RECORDING_SPAN_S):
        bad.append(f"--align-window {window}")
    intr = getattr(ns, "intrinsics", None)
    if intr is not None and not (len(intr) in (4, 8) and _finite(intr) and min(intr[:2]) > 0 and min(intr[2:4]) >= 0):
        bad.append(f"--intrinsics {intr}")
    if command == "eval" and not (_finite([ns.max_gap, ns.offset]) and ns.max_gap > 0):
        bad.append(f"--max-gap {ns.max_gap} --offset {ns.offset}")
    if command == "eval" and ns.labels is not None and len(ns.labels) != len(ns.est):
        bad.append(f"--labels {ns.labels} for {len(ns.est)} estimates")
    decl = getattr(ns, "declination", None)
    if decl is not None and not (_finite([decl]) and -180 <= decl <= 180):
        bad.append(f"--declination {decl}")
    if getattr(ns, "topic", None) or getattr(ns, "skip_topic", None):  # the cases' inputs: no bag, no ULog
        bad.append(f"--topic {ns.topic} --skip-topic {ns.skip_topic}: the input is not a ROS bag or a ULog")
    if command == "batch" and ns.engine not in ("auto", "ray", "process"):
        bad.append(f"--engine {ns.engine!r}")
    if command == "augment" and not (ns.range or ns.mag):
        bad.append("augment without --range or --mag")
    if command == "demo" and ns.vo_frontend and ns.slow_error == "map":
        bad.append("demo --vo-frontend --slow-error map")
    if command == "live":
        bad += _live_problems(ns)
    if command == "replay-mavlink":
        bad += _replay_problems(ns)
    if getattr(ns, "config", None) is not None and Path(ns.config).name == "case.yaml" and config.must_refuse:
        bad.append(f"--config: {config.must_refuse}")
    return bad


URL = re.compile(r"^(udpin|udpout|udp|tcp|tcpin|udpbcast):[^:]+:(\d{1,5})$|^/dev/\S+?(,\d+)?$")


def _url_ok(url: str | None, optional: bool = True) -> bool:
    if url is None:
        return optional
    m = URL.match(url)
    return bool(m) and (m.group(2) is None or 0 < int(m.group(2)) < 65536) and not (m.group(3) == ",0")


def _in(value, lo: float, hi: float, lo_open: bool = False) -> bool:
    return value is None or (_finite([value]) and (value > lo if lo_open else value >= lo) and value <= hi)


def _new_file_ok(path: str | None) -> bool:
    return path is None or (path != "" and not os.path.lexists(path) and _writable(os.path.realpath(path)))


def _live_problems(ns) -> list[str]:
    """``uavpose live``: URLs pymavlink takes (two different ones), a rate in (0, 1000] Hz, a lag in
    [0, 5] s, a positive idle time, a log file that does not exist yet."""
    bad = []
    if not (_url_ok(ns.mavlink, optional=False) and _url_ok(ns.vo_in)) or ns.vo_in == ns.mavlink:
        bad.append(f"--mavlink {ns.mavlink!r} --vo-in {ns.vo_in!r}")
    if not (_in(ns.rate, 0, 1000, True) and _in(ns.lag, 0, 5) and _in(ns.idle_exit, 0, 1e6, True)):
        bad.append(f"--rate {ns.rate} --lag {ns.lag} --idle-exit {ns.idle_exit}")
    if not _new_file_ok(ns.log):
        bad.append(f"--log {ns.log!r}: exists, empty or not writable")
    return bad


def _replay_problems(ns) -> list[str]:
    """``uavpose replay-mavlink``: URLs, a speed in (0, 1000], fractions in [0, 0.99], a positive
    duration, a VO loss 0 <= T0 < T1, a record file that does not exist yet."""
    bad = []
    if not (_url_ok(ns.to, optional=False) and _url_ok(ns.vo_to)):
        bad.append(f"--to {ns.to!r} --vo-to {ns.vo_to!r}")
    if not (_in(ns.speed, 0, 1000, True) and all(_in(v, 0, 0.99) for v in (ns.loss, ns.duplicate, ns.reorder))
            and _in(ns.duration, 0, 1e7, True) and _in(ns.linger, 0, 3600)):
        bad.append(f"--speed {ns.speed} --loss {ns.loss} --duplicate {ns.duplicate} --reorder {ns.reorder}")
    if ns.vo_loss is not None and not (_finite(ns.vo_loss) and 0 <= ns.vo_loss[0] < ns.vo_loss[1]):
        bad.append(f"--vo-loss {ns.vo_loss}")
    if not _new_file_ok(ns.record):
        bad.append(f"--record {ns.record!r}: exists, empty or not writable")
    return bad


def _writable(real: str) -> bool:
    """Whether the nearest folder above ``real`` that exists can be written."""
    parent = os.path.dirname(real)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    return os.access(parent, os.W_OK | os.X_OK)


def _out_problems(out: str, work: Path, inputs: list[str], overwrite: bool) -> list[str]:
    """What is wrong with ``--out``: every path outside the case folder offered is one that must be
    refused (a file, a folder not uavpose's, under a file)."""
    if not _inside(out, work.parent):
        return ["outside the case"]
    if any(_inside(out, Path(os.path.realpath(p))) or _inside(p, Path(os.path.realpath(out))) for p in inputs):
        return ["is, lies inside or holds an input"]
    real = os.path.realpath(out)
    if os.path.exists(real) and not os.path.isdir(real):
        return ["a file"]
    if not _writable(real):
        return ["in a folder that is not writable"]
    if os.path.isdir(real) and os.listdir(real) and not (overwrite and os.path.isfile(os.path.join(real, MARKER))):
        return ["a folder that may not be replaced"]
    return []


@settings(max_examples=400, database=None, deadline=None)
@given(case=config_cases())
def test_a_config_file_is_refused_by_name_exactly_when_the_oracle_says(case, tmp_path_factory):
    """``load_yaml`` on a random config file: one the oracle refuses is a ConfigError naming the
    file; a file of defaults loads; anything else loads or is a ConfigError (never another)."""
    path = tmp_path_factory.mktemp("cfg") / "case.yaml"
    path.write_bytes(case.data)
    try:
        load_yaml(Config, path)
    except ConfigError as e:
        assert not case.all_default, f"a file of defaults refused: {e}"
        assert str(path) in str(e) and "\n" not in str(e)
    else:
        assert case.must_refuse is None, f"{case.data!r} loaded, but: {case.must_refuse}"
