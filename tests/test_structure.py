"""The package's structure, as docs/architecture.md describes it: layers whose imports point one
way, no import cycle, no code for real recordings loading the simulator, modules and functions of
a readable size, and no private name used from another module (tests included)."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src" / "uavpose"

# Lower number = lower layer; a module may import its own layer or a lower one.
LAYERS = {
    "geometry": 0, "errors": 0, "config": 0, "dataset": 0,
    "filter": 1,
    "models": 2,
    "aiding": 3,
    "align": 4, "align_motion": 4, "estimator": 5, "pipeline": 6, "online": 6, "replay": 6,
    "io": 7, "eval": 7, "sim": 7, "vo": 7,
    "app": 8,
    "cli": 9,
}
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 60


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(SRC.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The uavpose modules ``path`` imports (relative imports resolved), at any depth in the file."""
    name = _module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod.startswith("uavpose"):
                found.add(mod)
                found.update(f"{mod}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names if a.name.startswith("uavpose"))
    modules = {_module_name(p) for p in SRC.rglob("*.py")}
    return {m for m in found if m in modules} - {name}


def _layer(module: str) -> int | None:
    parts = module.split(".")
    return LAYERS.get(parts[1]) if len(parts) > 1 else None


SOURCES = sorted(SRC.rglob("*.py"))
GRAPH = {_module_name(p): _imports(p) for p in SOURCES}


def test_every_module_has_a_layer():
    assert [m for m in GRAPH if m != "uavpose" and _layer(m) is None] == []


@pytest.mark.parametrize("module", sorted(GRAPH))
def test_imports_point_down_the_layers(module):
    own = _layer(module)
    if own is None:
        return
    upward = sorted(m for m in GRAPH[module] if (_layer(m) or 0) > own)
    assert upward == [], f"{module} (layer {own}) imports a higher layer"


def test_no_import_cycle():
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(m: str, stack: list[str]) -> bool:
        state[m] = 1
        for n in sorted(GRAPH.get(m, ())):
            if n.startswith(m + "."):
                continue  # a package's __init__ re-exporting its own modules
            if state.get(n) == 1 and not m.startswith(n + "."):
                cycle.extend(stack[stack.index(n):] + [n] if n in stack else [m, n])
                return True
            if state.get(n) is None and visit(n, stack + [n]):
                return True
        state[m] = 2
        return False

    for m in sorted(GRAPH):
        if state.get(m) is None and visit(m, [m]):
            break
    assert cycle == []


@pytest.mark.parametrize("package", ["filter", "models", "aiding", "io", "eval", "vo"])
def test_code_for_real_recordings_never_imports_the_simulator(package):
    offenders = sorted(m for m in GRAPH if m.startswith(f"uavpose.{package}")
                       for n in GRAPH[m] if n.startswith("uavpose.sim"))
    assert offenders == []


def test_running_a_recording_loads_no_simulator_module():
    code = ("import sys, uavpose.app.run, uavpose.io.truth, uavpose.vo.images, uavpose.eval.report; "
            "print([m for m in sys.modules if m.startswith('uavpose.sim')])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


@pytest.mark.parametrize("path", SOURCES, ids=lambda p: str(p.relative_to(SRC)))
def test_modules_and_functions_fit_on_a_few_screens(path):
    text = path.read_text()
    assert len(text.splitlines()) <= MAX_MODULE_LINES
    long = [f"{n.name} ({n.end_lineno - n.lineno + 1} lines)" for n in ast.walk(ast.parse(text))
            if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and n.end_lineno - n.lineno + 1 > MAX_FUNCTION_LINES]
    assert long == []


def _private_uses(path: Path) -> list[str]:
    """Private names (``_x``) taken from another module: imported, or read off a module or object."""
    tree = ast.parse(path.read_text())
    uses = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            uses += [f"line {node.lineno}: from {node.module} import {a.name}" for a in node.names
                     if a.name.startswith("_") and not a.name.startswith("__")]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            if not (isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                uses.append(f"line {node.lineno}: {ast.unparse(node)}")
    return uses


@pytest.mark.parametrize("path", SOURCES + sorted((ROOT / "tests").rglob("*.py")) + sorted((ROOT / "benchmarks").rglob("*.py")),
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_no_private_name_is_used_from_another_module(path):
    assert _private_uses(path) == []
