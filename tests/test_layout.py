"""The layout a next engineer can carry on: short modules, no import circle, no diary.

An import circle counts imports inside functions too: a deferred import hides a circle
from Python, not from a reader.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("corerl_jax", "envs_jax")
MAX_LINES = 500


def _modules(root: Path = ROOT) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's __init__)."""
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            parts = list(path.relative_to(root).with_suffix("").parts)
            is_pkg = parts[-1] == "__init__"
            mods[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return mods


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Each module's imports of the packages' own modules, wherever in the file they are."""
    mods = _modules(root)

    def known(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for mod, (path, is_pkg) in mods.items():
        package = mod if is_pkg else mod.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps.update(known(a.name) for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                    full = f"{base}.{node.module}" if node.module else base
                else:
                    full = node.module or ""
                # ``from pkg import mod`` names a module, ``from mod import f`` a function
                deps.update(known(f"{full}.{a.name}") for a in node.names)
        deps.discard(None)
        deps.discard(mod)
        graph[mod] = deps
    return graph


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while (w := stack.pop()) != v:
                comp.append(w)
            comp.append(v)
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_no_import_circle():
    assert circles(import_graph()) == []


def test_a_deferred_import_circle_is_found(tmp_path):
    pkg = tmp_path / "corerl_jax"
    pkg.mkdir()
    (tmp_path / "envs_jax").mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from corerl_jax import b\n")
    (pkg / "b.py").write_text("def f():\n    from corerl_jax.c import g\n")
    (pkg / "c.py").write_text("def g():\n    from . import a\n")
    (pkg / "d.py").write_text("from corerl_jax.a import x\n")
    assert circles(import_graph(tmp_path)) == [["corerl_jax.a", "corerl_jax.b", "corerl_jax.c"]]


def test_no_module_over_500_lines():
    long = {str(p.relative_to(ROOT)): n for p, _ in _modules().values()
            if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert long == {}


def test_no_measurement_diary_in_readme_configs_or_library():
    files = [ROOT / "README.md", *sorted((ROOT / "configs").rglob("*.yaml")),
             *(p for p, _ in _modules().values())]
    dated = [str(p.relative_to(ROOT)) for p in files if "UTC" in p.read_text()]
    assert dated == []


def test_envs_jax_imports_nothing_of_corerl_jax():
    graph = import_graph()
    upward = {m: sorted(d for d in deps if d.startswith("corerl_jax"))
              for m, deps in graph.items() if m.startswith("envs_jax")}
    assert {m: d for m, d in upward.items() if d} == {}
