"""The layout a next engineer can carry on: short modules, no import circle, no diary.

An import circle counts imports inside functions too: a deferred import hides a circle
from Python, not from a reader. The circle check reads the whole repository (the
library, the benchmarks, the notebooks' sources, the tests), and a script's import of a
sibling module by its bare name (``import benchlib``: the script's folder is on
``sys.path``) counts as an import of that file, and so does ``__import__("name")`` or
``importlib.import_module("name")`` with a literal name.

Inside ``corerl_jax`` each package is one room, and each loose module at the top is one:
no room imports one that imports it back, however far round. A package's ``__main__``
is a room of its own: ``python -m`` runs it and nothing imports it, so it is the top.
"""

from __future__ import annotations

import ast
from pathlib import Path

import corerl_jax

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("corerl_jax", "envs_jax")
MAX_LINES = 500
MAX_LOOSE = 8  # the modules a user or a new engineer opens first (and __init__.py)
SKIP_DIRS = {"build", "dist", "node_modules", "runs", "site-packages", "venv"}


def _modules(root: Path = ROOT, dirs: tuple[str, ...] | None = PACKAGES
             ) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (file, is a package's __init__), of ``dirs`` (None: every
    Python file of the repository outside hidden and build folders)."""
    files = ([p for d in dirs for p in (root / d).rglob("*.py")] if dirs is not None else
             [p for p in root.rglob("*.py")
              if not any(part.startswith(".") or part in SKIP_DIRS
                         for part in p.relative_to(root).parts[:-1])])
    mods = {}
    for path in sorted(files):
        parts = list(path.relative_to(root).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        mods[".".join(parts[:-1] if is_pkg else parts)] = (path, is_pkg)
    return mods


def import_graph(root: Path = ROOT, dirs: tuple[str, ...] | None = PACKAGES
                 ) -> dict[str, set[str]]:
    """Each module's imports of the repository's own modules, wherever in the file they are."""
    mods = _modules(root, dirs)
    by_file = {path: mod for mod, (path, _) in mods.items()}

    def known(name: str) -> str | None:
        while name and name not in mods:
            name = name.rpartition(".")[0]
        return name or None

    def sibling(name: str, path: Path) -> str | None:
        """A bare ``import x`` of a script: x.py (or x/) in its folder or one above."""
        top = name.partition(".")[0]
        for folder in path.parents:
            for candidate in (folder / f"{top}.py", folder / top / "__init__.py"):
                if candidate in by_file:
                    return by_file[candidate]
            if folder == root:
                return None
        return None

    def resolve(name: str, path: Path) -> str | None:
        return known(name) or sibling(name, path)

    graph = {}
    for mod, (path, is_pkg) in mods.items():
        package = mod if is_pkg else mod.rpartition(".")[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps.update(resolve(a.name, path) for a in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1])
                    full = f"{base}.{node.module}" if node.module else base
                else:
                    full = node.module or ""
                # ``from pkg import mod`` names a module, ``from mod import f`` a function
                deps.update(resolve(f"{full}.{a.name}", path) for a in node.names)
            elif (isinstance(node, ast.Call) and node.args
                  and isinstance(node.args[0], ast.Constant)
                  and isinstance(node.args[0].value, str)
                  and getattr(node.func, "id", getattr(node.func, "attr", None))
                  in ("__import__", "import_module")):  # a literal name: an import too
                deps.add(resolve(node.args[0].value, path))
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


def room(module: str) -> str:
    """The room of a corerl_jax module: its package below the top, or itself when loose;
    a package's ``__main__`` is a room of its own."""
    parts = module.split(".")
    if parts[-1] == "__main__":
        return module
    return ".".join(parts[:2])


def room_graph(graph: dict[str, set[str]]) -> dict[str, dict[str, list[str]]]:
    """corerl_jax's rooms -> the rooms they import -> the module imports that tie them."""
    rooms: dict[str, dict[str, list[str]]] = {}
    for mod, deps in graph.items():
        if not mod.startswith("corerl_jax."):
            continue
        for dep in deps:
            if dep.startswith("corerl_jax.") and room(dep) != room(mod):
                rooms.setdefault(room(mod), {}).setdefault(room(dep), []).append(
                    f"{mod} -> {dep}")
    return rooms


def test_no_import_circle_in_the_whole_repository():
    found = circles(import_graph(dirs=None))
    assert found == [], (f"import circles: {found}; cut each by moving what both sides use"
                         " into a module that both import and that imports neither")


def test_no_package_of_corerl_jax_imports_one_that_imports_it():
    rooms = room_graph(import_graph())
    found = circles({r: set(deps) for r, deps in rooms.items()})
    ties = {f"{a} -> {b}": rooms[a][b] for c in found for a in c for b in c
            if b in rooms.get(a, {})}
    assert found == [], f"rooms in a circle: {found}; tied by {ties}"


def test_at_most_8_modules_loose_at_corerl_jax_top_and_no_file_at_an_old_path():
    # __init__.py is the package's face (its API names, the version, the old paths), not a room
    loose = sorted(p.name for p in (ROOT / "corerl_jax").glob("*.py") if p.name != "__init__.py")
    assert len(loose) <= MAX_LOOSE, (
        f"{len(loose)} modules loose at corerl_jax/'s top: {loose}; a module that is not"
        " one of the few a user opens first belongs in the package of its job")
    # an old path is served by corerl_jax's import hook (DEPRECATED_PATHS), never by a file
    stale = [old for old in corerl_jax.DEPRECATED_PATHS
             if (ROOT / f"{old.replace('.', '/')}.py").exists()]
    assert stale == []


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


def test_a_circle_of_scripts_by_bare_names_and_of_packages_is_found(tmp_path):
    bench = tmp_path / "benchmarks" / "speed"
    bench.mkdir(parents=True)
    (bench / "peers.py").write_text("import throughput\n")
    (bench / "throughput.py").write_text("def f():\n    return __import__('peers')\n")
    (tmp_path / "benchmarks" / "lib.py").write_text("")
    (bench / "run.py").write_text("import lib\nimport numpy\n")  # a folder up; not ours
    graph = import_graph(tmp_path, dirs=None)
    assert graph["benchmarks.speed.run"] == {"benchmarks.lib"}
    assert circles(graph) == [["benchmarks.speed.peers", "benchmarks.speed.throughput"]]
    pkg = tmp_path / "corerl_jax"
    for sub in ("outputs", "sweep"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "outputs" / "plot.py").write_text("from corerl_jax.sweep.live import note\n")
    (pkg / "sweep" / "live.py").write_text("")
    (pkg / "sweep" / "outputs.py").write_text("from corerl_jax.outputs import plot\n")
    (pkg / "sweep" / "__main__.py").write_text("from corerl_jax import cli\n")
    (pkg / "cli.py").write_text("from corerl_jax.sweep import outputs\n")
    rooms = room_graph(import_graph(tmp_path, dirs=("corerl_jax",)))
    assert circles({r: set(d) for r, d in rooms.items()}) == [
        ["corerl_jax.outputs", "corerl_jax.sweep"]]  # __main__ -> cli is no circle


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


def test_docs_layout_table_names_every_room_of_corerl_jax_and_the_lambda_schedule():
    table = (ROOT / "docs/sweep.md").read_text().split("## Layout of the code", 1)[1]
    table = table.split("\n## ", 1)[0]
    top = ROOT / "corerl_jax"
    rooms = [f"corerl_jax/{p.name}/" for p in sorted(top.iterdir())
             if (p / "__init__.py").is_file()]
    rooms += [f"{p.name}`" for p in sorted(top.glob("*.py"))]
    assert [r for r in rooms if r not in table] == []
    assert "`step_lambda`" in table  # the one entry point of the λ schedule
