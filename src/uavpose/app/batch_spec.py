"""The spec of ``uavpose batch``: the jobs (simulated scenarios with seed ranges, recordings) and
the config variants, read from YAML and expanded into one :class:`Task` per (input, variant).

Every check runs here, before any task starts; a problem is a :class:`ConfigError` of one line
naming the spec file and the field (``spec.yaml: simulations[0].seeds: ...``). Relative paths are
taken from the spec file's folder; globs are expanded here, where the spec is read. A task holds
paths and plain config dicts, never data: its inputs are read where it runs.

The spec (every key optional but one of ``simulations`` / ``recordings``)::

    simulations:
      - {scenario: paper-outdoor, seeds: 0-99, slow_error: map}   # seeds: A-B, N or [N, ...]
    recordings:
      - {input: flights/*.bag, vo: vo.tum, gt: gt.csv, range: range0, config: base.yaml}
    variants:
      - {name: white, overrides: {vision.vo_error_model: white}}
      - {name: sweep, config: base.yaml, grid: {vision.sigma_p_m: [0.3, 0.5]}}
    reports: true     # report.html in every run folder
    retries: 3        # reruns of a task whose worker died

A parameter is a dotted path into the estimator config (``vision.sigma_p_m``); ``sim.`` ones
(``sim.vo.pos_white_C_m``) set the simulator's config of simulated tasks.
"""

from __future__ import annotations

import copy
import dataclasses
import glob
import itertools
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ..config import Config, from_dict, to_dict
from ..errors import ConfigError
from ..sim.config import SimConfig
from ..sim.scenarios import SCENARIOS, default_config
from .demo import DemoConfig, map_demo_config

TOP_KEYS = ("simulations", "recordings", "variants", "reports", "retries")
SIM_KEYS = ("scenario", "seeds", "slow_error", "name")
REC_KEYS = ("input", "vo", "vo_format", "gt", "range", "calib", "config", "align_window", "declination",
            "vo_frontend", "causal", "name")
VARIANT_KEYS = ("name", "config", "overrides", "grid")
_SEEDS = re.compile(r"^\s*(\d+)\s*-\s*(\d+)\s*$")


@dataclass(frozen=True)
class Task:
    """One (input, variant): what a worker needs to run it and write ``runs/<name>/``.

    ``kind`` "simulation": ``scenario``, ``seed``, ``demo`` (the resolved DemoConfig as a plain
    dict). ``kind`` "recording": ``options`` (``uavpose run``'s, paths absolute) and
    ``config_yaml`` (the variant's config file text, written beside the run; None: defaults)."""

    name: str
    kind: str
    variant: str
    params: dict = field(default_factory=dict)
    scenario: str | None = None
    seed: int | None = None
    slow_error: str | None = None
    demo: dict | None = None
    options: dict | None = None
    config_yaml: str | None = None

    @property
    def input(self) -> str:
        return self.scenario if self.kind == "simulation" else self.options["input"]


@dataclass(frozen=True)
class BatchSpec:
    path: Path
    tasks: tuple[Task, ...]
    reports: bool = True
    retries: int = 3
    inputs: tuple[str, ...] = ()  # every input path (the output may not be, hold or lie in one)


def _mapping(value: Any, where: str, keys: tuple[str, ...]) -> dict:
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a mapping, got {value!r}")
    unknown = sorted(set(value) - set(keys))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {list(keys)}")
    return value


def _list(value: Any, where: str) -> list:
    if value is None:
        return []
    if not isinstance(value, list):
        raise ConfigError(f"{where}: expected a list, got {value!r}")
    return value


def parse_seeds(value: Any, where: str) -> list[int]:
    """``A-B`` (inclusive), one integer, or a list of integers, each >= 0."""
    if isinstance(value, bool):
        value = None
    if isinstance(value, int):
        value = [value]
    if isinstance(value, str) and _SEEDS.match(value):
        a, b = (int(g) for g in _SEEDS.match(value).groups())
        if b < a:
            raise ConfigError(f"{where}: the range {value!r} ends before it starts")
        return list(range(a, b + 1))
    if isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                                 for s in value):
        return list(value)
    raise ConfigError(f"{where}: expected a seed range A-B, an integer >= 0 or a list of them, got {value!r}")


def _read_yaml(path: Path, where: str) -> dict:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError:
        raise ConfigError(f"{where}: {path} is not UTF-8 text") from None
    except OSError as e:
        raise ConfigError(f"{where}: cannot read {path} ({e.strerror})") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{where}: {path} is not valid YAML ({str(e).splitlines()[0]})") from None
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: {path}: expected a mapping at the top level")
    return data


def _set_path(tree: dict, dotted: str, value: Any, where: str, prefix: str = "") -> None:
    """``tree`` with ``value`` at the dotted path, which must name an existing leaf (``prefix``:
    the tree's own name in messages, "sim." for the simulator's)."""
    node, parts = tree, dotted.split(".")
    for i, part in enumerate(parts):
        if not isinstance(node, dict) or part not in node:
            known = sorted(node) if isinstance(node, dict) else []
            raise ConfigError(f"{where}: unknown parameter {prefix + dotted!r} ("
                              f"{prefix + '.'.join(parts[:i]) or 'top level'} has {known})")
        if i == len(parts) - 1:
            if isinstance(node[part], dict):
                raise ConfigError(f"{where}: {prefix + dotted!r} is a section, not a parameter")
            node[part] = value
        node = node[part]


def _deep_merge(base: dict, top: dict) -> dict:
    out = dict(base)
    for k, v in top.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


@dataclass(frozen=True)
class Variant:
    name: str
    base: dict  # the config file's raw content (estimator keys)
    params: dict  # dotted parameter -> value


def _params(v: dict, key: str, where: str) -> dict:
    """``v[key]`` (overrides or grid): a mapping of parameters that exist in the config trees."""
    params = v.get(key) or {}
    if not isinstance(params, dict):
        raise ConfigError(f"{where}.{key}: expected a mapping of parameter: value, got {params!r}")
    trees = {"estimator": to_dict(Config()), "sim": to_dict(default_config("paper-outdoor"))}
    for name, value in params.items():
        name = str(name)
        sim = name.startswith("sim.")
        _set_path(copy.deepcopy(trees["sim" if sim else "estimator"]), name[4:] if sim else name, value,
                  f"{where}.{key}", "sim." if sim else "")
    return params


def _variants(raw: Any, folder: Path, where: str) -> list[Variant]:
    items = _list(raw, where)
    if not items:
        return [Variant("default", {}, {})]
    out = []
    for i, v in enumerate(items):
        w = f"{where}[{i}]"
        v = _mapping(v, w, VARIANT_KEYS)
        name = v.get("name", f"v{i}")
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.+=-]+", name):
            raise ConfigError(f"{w}.name: expected letters, digits and _ . + = -, got {name!r}")
        base = _read_yaml(folder / v["config"], f"{w}.config") if "config" in v else {}
        overrides, grid = _params(v, "overrides", w), _params(v, "grid", w)
        for key, values in grid.items():
            if not isinstance(values, list) or not values:
                raise ConfigError(f"{w}.grid.{key}: expected a non-empty list of values, got {values!r}")
        combos = list(itertools.product(*grid.values())) if grid else [()]
        for k, combo in enumerate(combos):
            params = {**overrides, **dict(zip(grid, combo))}
            out.append(Variant(name if not grid else f"{name}-{k:03d}", base, params))
    return out


def _estimator(base_cfg: Config, variant: Variant, where: str) -> Config:
    tree = _deep_merge(to_dict(base_cfg), variant.base)
    for key, value in variant.params.items():
        if not key.startswith("sim."):
            _set_path(tree, key, value, where)
    return from_dict(Config, tree, where)


def _sim_config(sim: SimConfig, variant: Variant, where: str) -> SimConfig:
    tree = to_dict(sim)
    for key, value in variant.params.items():
        if key.startswith("sim."):
            _set_path(tree, key[4:], value, where)
    return from_dict(SimConfig, tree, where)


def _sim_tasks(entry: Any, variants: list[Variant], where: str) -> list[Task]:
    e = _mapping(entry, where, SIM_KEYS)
    scenario = e.get("scenario", "paper-outdoor")
    if scenario not in SCENARIOS:
        raise ConfigError(f"{where}.scenario: expected one of {sorted(SCENARIOS)}, got {scenario!r}")
    if "seeds" not in e:
        raise ConfigError(f"{where}.seeds: missing (a seed range A-B, an integer or a list)")
    seeds = parse_seeds(e["seeds"], f"{where}.seeds")
    slow = e.get("slow_error", "camera")
    if slow not in ("camera", "map"):
        raise ConfigError(f"{where}.slow_error: expected 'camera' or 'map', got {slow!r}")
    base = map_demo_config(scenario) if slow == "map" else DemoConfig(scenario=scenario, sim=default_config(scenario))
    stem = e.get("name", scenario + ("-map" if slow == "map" else ""))
    tasks = []
    for v in variants:
        vw = f"{where} with variant {v.name}: config"
        cfg = dataclasses.replace(base, estimator=_estimator(base.estimator, v, vw), sim=_sim_config(base.sim, v, vw))
        demo = to_dict(cfg)
        tasks += [Task(f"{stem}-s{s:03d}__{v.name}", "simulation", v.name, v.params, scenario, s, slow, demo)
                  for s in seeds]
    return tasks


def _path(value: Any, folder: Path, where: str, must_exist: bool = True) -> str:
    if not isinstance(value, (str, int, float)) or isinstance(value, bool):
        raise ConfigError(f"{where}: expected a path, got {value!r}")
    p = (folder / str(value)).resolve() if not Path(str(value)).is_absolute() else Path(str(value))
    if must_exist and not p.exists():
        raise ConfigError(f"{where}: {p}: no such file or folder")
    return str(p)


def _recording_options(e: dict, folder: Path, where: str) -> dict:
    opts: dict = {}
    for key in ("vo", "gt", "range", "calib"):
        if key in e:
            opts[key] = _path(e[key], folder, f"{where}.{key}")
    choices = {"vo_format": ("auto", "tum", "orbslam3", "kitti", "euroc_gt"), "vo_frontend": ("auto", "on", "off")}
    for key, allowed in choices.items():
        if key in e and e[key] not in allowed:
            raise ConfigError(f"{where}.{key}: expected one of {list(allowed)}, got {e[key]!r}")
        opts[key] = e.get(key, "auto")
    if "align_window" in e:
        w = e["align_window"]
        if not (isinstance(w, list) and len(w) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in w)):
            raise ConfigError(f"{where}.align_window: expected [T0, T1] in seconds, got {w!r}")
        opts["align_window"] = [float(x) for x in w]
    if "declination" in e:
        if isinstance(e["declination"], bool) or not isinstance(e["declination"], (int, float)):
            raise ConfigError(f"{where}.declination: expected degrees, got {e['declination']!r}")
        opts["declination"] = float(e["declination"])
    if not isinstance(e.get("causal", False), bool):  # kept for old specs: every run is causal now,
        raise ConfigError(f"{where}.causal: expected true or false, got {e['causal']!r}")  # as run's --causal
    return opts


def _recording_inputs(e: dict, folder: Path, where: str) -> list[str]:
    if "input" not in e:
        raise ConfigError(f"{where}.input: missing (a recording's path or a glob)")
    pattern = _path(e["input"], folder, f"{where}.input", must_exist=False)
    if glob.has_magic(pattern):
        found = sorted(glob.glob(pattern))
        if not found:
            raise ConfigError(f"{where}.input: {pattern}: no recording matches")
        return found
    if not Path(pattern).exists():
        raise ConfigError(f"{where}.input: {pattern}: no such file or folder")
    return [pattern]


def _recording_tasks(entry: Any, variants: list[Variant], folder: Path, where: str) -> list[Task]:
    e = _mapping(entry, where, REC_KEYS)
    opts = _recording_options(e, folder, where)
    file_base = _read_yaml(Path(_path(e["config"], folder, f"{where}.config")), f"{where}.config") if "config" in e else {}
    tasks = []
    for v in variants:
        tree = _deep_merge(file_base, v.base)
        for key, value in v.params.items():
            if not key.startswith("sim."):
                tree = _deep_merge(tree, _nested(key, value))
        from_dict(Config, tree, f"{where} with variant {v.name}: config")  # the variant's config must load
        text = yaml.safe_dump(tree, sort_keys=False) if tree else None
        for path in _recording_inputs(e, folder, where):
            stem = e.get("name", Path(path).stem or Path(path).name)
            tasks.append(Task(f"{stem}__{v.name}", "recording", v.name, v.params,
                              options={"input": path, **opts}, config_yaml=text))
    return tasks


def _nested(dotted: str, value: Any) -> dict:
    out: Any = value
    for part in reversed(dotted.split(".")):
        out = {part: out}
    return out


def load_spec(path: str | Path) -> BatchSpec:
    """The spec file read, checked and expanded into its tasks (names unique)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such spec file")
    raw = _mapping(_read_yaml(path, str(path)), str(path), TOP_KEYS)
    folder = path.resolve().parent
    variants = _variants(raw.get("variants"), folder, f"{path}: variants")
    tasks: list[Task] = []
    for i, e in enumerate(_list(raw.get("simulations"), f"{path}: simulations")):
        tasks += _sim_tasks(e, variants, f"{path}: simulations[{i}]")
    for i, e in enumerate(_list(raw.get("recordings"), f"{path}: recordings")):
        tasks += _recording_tasks(e, variants, folder, f"{path}: recordings[{i}]")
    if not tasks:
        raise ConfigError(f"{path}: no task (give simulations or recordings)")
    names = [t.name for t in tasks]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ConfigError(f"{path}: tasks with the same name {dup[:3]} (give the entries a name)")
    reports, retries = raw.get("reports", True), raw.get("retries", 3)
    if not isinstance(reports, bool):
        raise ConfigError(f"{path}: reports: expected true or false, got {reports!r}")
    if isinstance(retries, bool) or not isinstance(retries, int) or retries < 0:
        raise ConfigError(f"{path}: retries: expected an integer >= 0, got {retries!r}")
    inputs = sorted({v for t in tasks if t.options for k, v in t.options.items()
                     if k in ("input", "vo", "gt", "range", "calib")})
    return BatchSpec(path, tuple(tasks), reports, retries, tuple(inputs))


__all__ = ["BatchSpec", "Task", "load_spec", "parse_seeds"]
