"""The modules that moved into packages keep their old paths for one release.

``corerl_jax.results`` is ``corerl_jax.outputs.results`` itself (the same module object:
private names and monkeypatching work through either), imported with a DeprecationWarning
at the importer's line; ``python -m corerl_jax.plot DIR`` still draws the figures. And
nothing in the repository uses an old path: the suite turns the warning into an error
(pyproject.toml's ``filterwarnings``), and the text of every file is read for them.
"""

from __future__ import annotations

import importlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import corerl_jax
from corerl_jax.outputs.results import write_csv
from tests.test_results_plot import _columns

ROOT = Path(__file__).resolve().parents[1]
OLD = sorted(corerl_jax.DEPRECATED_PATHS)
SKIP_DIRS = {"build", "dist", "node_modules", "runs", "site-packages", "venv"}
# the hook's own definition, and this file, name the old paths on purpose
THE_HOOK = {ROOT / "corerl_jax" / "__init__.py", Path(__file__).resolve()}


def _forget(monkeypatch, old: str) -> None:
    """As if ``old`` were never imported in this process (restored after the test)."""
    monkeypatch.delitem(sys.modules, old, raising=False)
    monkeypatch.delattr(corerl_jax, old.rpartition(".")[2], raising=False)


@pytest.mark.parametrize("old", OLD)
def test_an_old_path_is_the_moved_module_with_a_warning_at_the_importers_line(
        old, monkeypatch):
    new = importlib.import_module(corerl_jax.DEPRECATED_PATHS[old])
    _forget(monkeypatch, old)
    with pytest.warns(DeprecationWarning, match=re.escape(f"{old} moved to {new.__name__}")
                      ) as caught:
        namespace = {}
        exec(compile(f"import {old} as module", __file__, "exec"), namespace)  # an import line
        module = namespace["module"]
    assert module is new and sys.modules[old] is new
    assert new.__spec__.name == new.__name__  # its own spec, not the old path's
    assert {w.filename for w in caught} == {__file__}


def test_from_corerl_jax_import_an_old_name_and_its_private_helpers(monkeypatch):
    from corerl_jax.outputs import plot as new

    _forget(monkeypatch, "corerl_jax.plot")
    with pytest.warns(DeprecationWarning, match="corerl_jax.plot moved to"):
        from corerl_jax.plot import _bulk

        from corerl_jax import plot
    assert plot is new and _bulk is new._bulk


def test_an_old_name_of_the_atomic_writer_resolves_with_a_warning():
    from corerl_jax.outputs import results
    from corerl_jax.runtime import atomic

    with pytest.warns(DeprecationWarning, match="runtime.atomic.atomic_write"):
        assert results.atomic_write is atomic.atomic_write
    with pytest.raises(AttributeError):
        results.no_such_name  # noqa: B018


def test_python_m_corerl_jax_plot_still_draws_the_figures(tmp_path):
    write_csv(tmp_path / "results.csv", _columns())
    proc = subprocess.run([sys.executable, "-m", "corerl_jax.plot", str(tmp_path),
                           "--no-stability"], capture_output=True, text=True, cwd=ROOT,
                          env=dict(os.environ, MPLBACKEND="Agg"), timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == [str(tmp_path / name) for name in
                                   ("improvement.png", "lambda_tradeoff.png", "lambda.png")]
    assert "DeprecationWarning: corerl_jax.plot moved to corerl_jax.outputs.plot" in proc.stderr


def _repository_texts():
    """The repository's own text files: what git tracks or would track (not an install's
    ``*.egg-info``, a built ``site/`` or other ignored output)."""
    listed = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                            cwd=ROOT, capture_output=True, text=True, check=True).stdout
    for rel in sorted(set(listed.splitlines())):
        path, parts = ROOT / rel, Path(rel).parts
        if (path.suffix in {".py", ".md", ".ipynb", ".yaml", ".toml", ".txt", ".sh"}
                and path.is_file() and path not in THE_HOOK
                and not any(p.startswith(".") or p in SKIP_DIRS for p in parts[:-1])):
            yield path, path.read_text(encoding="utf-8", errors="replace")


def test_nothing_in_the_repository_names_an_old_path():
    short = "|".join(re.escape(o.rpartition(".")[2]) for o in OLD)
    dotted = re.compile(rf"(?<![\w.])corerl_jax\.({short})\b")
    filed = re.compile(rf"(?<![\w/])corerl_jax/({short})\.py\b")
    imported = re.compile(r"from corerl_jax import ([\w ,]+)")
    found = []
    for path, text in _repository_texts():
        names = {m[1] for m in dotted.finditer(text)} | {m[1] for m in filed.finditer(text)}
        for m in imported.finditer(text):
            names |= {n.split(" as ")[0].strip() for n in m[1].split(",")} & {
                o.rpartition(".")[2] for o in OLD}
        found += [f"{path.relative_to(ROOT)}: {n}" for n in sorted(names)]
    assert found == [], "old module paths (corerl_jax.DEPRECATED_PATHS names the new ones):\n" \
        + "\n".join(found)
