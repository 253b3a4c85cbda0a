"""The house stays one-way: no import circle, no import from a lower level to a higher one.

Every import in the packages is read from the source (module-level and function-level alike, so that
a lazy import cannot hide a cycle) and checked against the levels below, lowest first.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import networkx as nx
import pytest

from tests.support.paths import ROOT

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

#: Import name -> folder of each top package: rsopt, and the folders pyproject.toml maps into it.
SETUPTOOLS = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
FOLDERS = {"rsopt": "rsopt", **SETUPTOOLS["package-dir"]}
PACKAGES = tuple(FOLDERS)
#: The method and instance packages, found by rsopt through entry points.
PLUGINS = ("rsopt.solvers", "rsopt.baselines", "rsopt.instances")

#: Levels, lowest first: a module may import its own level and the levels below, never above.
LEVELS = [
    ("rsopt.core",),
    ("rsopt.engines",),
    ("rsopt.experiment",),
    ("rsopt.cli", "rsopt.cli_check", "rsopt.cli_replay", "rsopt.launch"),
    PLUGINS,
]


def _module(pkg: str, path: Path) -> str:
    parts = [pkg, *path.relative_to(ROOT / FOLDERS[pkg]).with_suffix("").parts]
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports() -> dict[str, set[str]]:
    """Each module of the packages and the modules of the packages it imports."""
    out: dict[str, set[str]] = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / FOLDERS[pkg]).rglob("*.py")):
            name = _module(pkg, path)
            found: set[str] = set()
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    found.update(a.name for a in node.names)
                elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                    found.add(node.module)
                    found.update(f"{node.module}.{a.name}" for a in node.names)
            out[name] = {m for m in found if m.split(".")[0] == "rsopt"}
    return out


def _level(module: str) -> int:
    for k, prefixes in enumerate(LEVELS):
        if any(module == p or module.startswith(p + ".") for p in prefixes):
            return k
    return -1  # the package roots (rsopt/__init__.py)


IMPORTS = _imports()


def _resolve(target: str) -> str | None:
    """The module an imported name lives in (``rsopt.core.model.Stop`` -> ``rsopt.core.model``)."""
    while target and target not in IMPORTS:
        target = target.rpartition(".")[0]
    return target or None


def test_every_module_has_a_level() -> None:
    """Each module of rsopt sits on one of the levels (a new top-level module must be placed)."""
    unplaced = sorted(m for m in IMPORTS if _level(m) < 0 and m not in PACKAGES)
    assert not unplaced


def test_no_upward_import() -> None:
    """No module imports a module of a higher level."""
    bad = []
    for mod, targets in IMPORTS.items():
        for t in targets:
            r = _resolve(t)
            if r is not None and r != mod and _level(r) > _level(mod):
                bad.append(f"{mod} -> {r}")
    assert not sorted(set(bad))


def test_rsopt_never_imports_the_method_and_instance_packages() -> None:
    """rsopt finds methods, engines and instances through entry points, never by import."""
    bad = sorted({f"{m} -> {t}" for m, ts in IMPORTS.items() if not _plugin(m) for t in ts if _plugin(t)})
    assert not bad


def _plugin(module: str) -> str | None:
    """The method or instance package a module belongs to, or None for rsopt's own."""
    return next((p for p in PLUGINS if module == p or module.startswith(p + ".")), None)


@pytest.mark.parametrize("pair", [("rsopt.solvers", "rsopt.baselines"), ("rsopt.baselines", "rsopt.solvers"),
                                  ("rsopt.instances", "rsopt.solvers"), ("rsopt.instances", "rsopt.baselines")],
                         ids=lambda pair: "->".join(p.rpartition(".")[2] for p in pair))
def test_the_top_packages_do_not_import_each_other(pair: tuple[str, str]) -> None:
    """Methods and instances depend on rsopt alone, not on each other."""
    a, b = pair
    bad = sorted({f"{m} -> {t}" for m, ts in IMPORTS.items() if _plugin(m) == a for t in ts if _plugin(t) == b})
    assert not bad


def test_no_import_circle() -> None:
    """The module graph has no cycle (function-level imports included)."""
    g = nx.DiGraph()
    for mod, targets in IMPORTS.items():
        for t in targets:
            r = _resolve(t)
            if r is not None and r != mod and not mod.startswith(r + ".") and r not in PACKAGES:
                g.add_edge(mod, r)
    cycles = [c for c in nx.simple_cycles(g) if len(c) > 1][:5]
    assert not cycles
