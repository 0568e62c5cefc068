"""The layers of the package and which way its imports run (docs/architecture.md).

Every module of ``swarmguard`` belongs to one layer; a module may import from its own layer and from
the layers below it, never from a layer above. Imports inside functions count too: a lazy import is
still a dependency. The test reads the source, so it fails on the import, not on a cycle at run
time.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import swarmguard

ROOT = Path(swarmguard.__file__).parent

#: lowest first; a name is a top-level module or package of swarmguard
LAYERS: list[tuple[str, set[str]]] = [
    ("ground", {"threads", "_jit", "arrays", "state", "params", "reach"}),
    (
        "sensing and motion",
        {"kinematics", "neighbors", "waypoints", "metrics", "intruders", "conflicts"},
    ),
    ("decisions", {"rules", "mechanisms", "safety"}),
    ("scenarios", {"scenario", "scenarios", "budget", "encounters"}),
    ("controllers and records", {"controllers", "run", "data"}),
    ("simulator", {"simulate"}),
    ("studies and outputs", {"experiments", "stability", "sweep", "io", "plots", "envs"}),
    ("faces", {"cli", "__main__"}),
]
LAYER = {name: i for i, (_, names) in enumerate(LAYERS) for name in names}


def _modules() -> list[Path]:
    return sorted(p for p in ROOT.rglob("*.py") if p.name != "__init__.py" or p.parent != ROOT)


def _owner(path: Path) -> str:
    return path.relative_to(ROOT).parts[0].removesuffix(".py")


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, top-level swarmguard module) of every package-internal import in ``path``."""
    tree = ast.parse(path.read_text(), str(path))
    pkg = path.relative_to(ROOT).parent.parts  # the importing module's package, below swarmguard
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0:
                if node.module and node.module.split(".")[0] == "swarmguard":
                    parts = node.module.split(".")[1:]
                else:
                    continue
            else:
                base = list(pkg[: len(pkg) - (node.level - 1)]) if node.level > 1 else list(pkg)
                if node.level - 1 > len(pkg):
                    raise AssertionError(f"{path}:{node.lineno}: relative import above the package")
                parts = base + (node.module.split(".") if node.module else [])
            if parts:
                out.append((node.lineno, parts[0]))
            else:  # from . import x (at the package root)
                out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.Import):
            for a in node.names:
                bits = a.name.split(".")
                if bits[0] == "swarmguard" and len(bits) > 1:
                    out.append((node.lineno, bits[1]))
    return out


def test_every_module_has_a_layer():
    missing = sorted({_owner(p) for p in _modules()} - set(LAYER))
    assert not missing, f"add these to LAYERS (and docs/architecture.md): {missing}"


@pytest.mark.parametrize("path", _modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_module_imports_a_layer_above_it(path):
    own = _owner(path)
    bad = [
        f"line {line}: {own} ({LAYERS[LAYER[own]][0]}) imports {dep} ({LAYERS[LAYER[dep]][0]})"
        for line, dep in _imports(path)
        if dep in LAYER and LAYER[dep] > LAYER[own]
    ]
    assert not bad, "\n".join(bad)


def test_reach_knows_nothing_of_swarms():
    for path in (ROOT / "reach").rglob("*.py"):
        deps = {dep for _, dep in _imports(path)} - {"reach"}
        assert not deps, f"{path.relative_to(ROOT)} imports {sorted(deps)}"


def test_only_plots_import_matplotlib():
    for path in _modules():
        if _owner(path) == "plots":
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom) and node.level == 0
                else []
            )
            assert not any(n.split(".")[0] == "matplotlib" for n in names), (
                f"{path.relative_to(ROOT)}:{node.lineno} imports matplotlib (figures live in plots/)"
            )


RULE_FILES = ("alliance", "cohesion", "dispersion", "evasion", "following", "homing")


@pytest.mark.parametrize("name", RULE_FILES)
def test_no_rule_imports_another_rule_or_the_simulator(name):
    path = ROOT / "rules" / f"{name}.py"
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 1 and node.module:
            assert node.module.split(".")[0] not in RULE_FILES, (
                f"rules/{name}.py:{node.lineno} imports rules/{node.module}.py: rules are "
                "composed by the rule table, not by each other"
            )
    deps = {dep for _, dep in _imports(path)}
    assert not deps & {"simulate", "mechanisms", "safety", "scenario"}, (name, deps)


def test_nothing_below_the_cli_prints():
    for path in _modules():
        if _owner(path) in {"cli", "__main__"}:
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            is_print = isinstance(node, ast.Call) and getattr(node.func, "id", None) == "print"
            is_std = (
                isinstance(node, ast.Attribute)
                and node.attr in {"stdout", "stderr"}
                and getattr(node.value, "id", None) == "sys"
            )
            if is_print or is_std:
                raise AssertionError(
                    f"{path.relative_to(ROOT)}:{node.lineno} prints: only cli.py prints "
                    "(report through return values, callbacks or warnings)"
                )
