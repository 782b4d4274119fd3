"""The tutorial notebooks: sources in sync, and each executed top to bottom in fast mode.

The sources are jupytext percent-format scripts, ``notebooks/NN_name.py``; the committed
``.ipynb`` files are generated from them (outputs cleared) by

    jupytext --update --to ipynb notebooks/[0-9]*.py

The sync check is a fast default test. Executing them is excluded from the default run
(minutes per notebook): ``python -m pytest -q -m notebooks``. Outputs go to a temporary
folder (``CORERL_NOTEBOOK_OUT``), not to ``runs/``.
"""

from __future__ import annotations

import time
from pathlib import Path

import jupytext
import nbformat
import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
SOURCES = sorted(NOTEBOOK_DIR.glob("[0-9]*.py"))
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("[0-9]*.ipynb"))
REGENERATE = "jupytext --update --to ipynb notebooks/[0-9]*.py"
TIMEOUT_S = 1800  # per cell; a fast-mode notebook takes minutes in all


def cell_sources(nb) -> list[tuple[str, str]]:
    """(cell type, source) of every cell: what a notebook says, outputs and ids aside."""
    return [(c.cell_type, c.source) for c in nb.cells]


def stale_cells(source: Path, notebook: Path) -> list[int]:
    """Indices of the cells where ``notebook`` differs from its jupytext ``source``."""
    want, have = cell_sources(jupytext.read(source)), cell_sources(nbformat.read(notebook, 4))
    n = max(len(want), len(have))
    return [i for i in range(n) if i >= len(want) or i >= len(have) or want[i] != have[i]]


def test_notebooks_found():
    assert {"01", "02", "03", "04", "05", "06"} <= {p.name[:2] for p in SOURCES}, SOURCES
    assert [p.stem for p in SOURCES] == [p.stem for p in NOTEBOOKS], \
        f"every notebooks/NN_name.py needs its .ipynb and back: run {REGENERATE}"


@pytest.mark.parametrize("source", SOURCES, ids=lambda p: p.stem)
def test_notebook_matches_its_source(source: Path) -> None:
    stale = stale_cells(source, source.with_suffix(".ipynb"))
    assert not stale, f"{source.with_suffix('.ipynb').name} is out of date with " \
                      f"{source.name} (cells {stale}): run {REGENERATE}"


def test_stale_notebook_is_caught(tmp_path: Path) -> None:
    source = SOURCES[0]
    nb = jupytext.read(source)
    nb.cells[-1].source += "\n# an edit made in the .py only"
    jupytext.write(nb, tmp_path / source.name)
    nbformat.write(nbformat.read(source.with_suffix(".ipynb"), 4),
                   tmp_path / source.with_suffix(".ipynb").name)
    assert stale_cells(tmp_path / source.name,
                       tmp_path / source.with_suffix(".ipynb").name) == [len(nb.cells) - 1]


@pytest.mark.notebooks
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_in_fast_mode(path: Path, tmp_path: Path, monkeypatch) -> None:
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    # committed as the repository wants them: fast mode, no outputs
    assert any(c.source.strip() == "FAST = True" or c.source.startswith("FAST = True  #")
               for c in code), f"{path.name}: no 'FAST = True' cell"
    assert all(not c.outputs and c.execution_count is None for c in code), \
        f"{path.name}: outputs are not cleared (clear them and run {REGENERATE})"
    monkeypatch.setenv("CORERL_NOTEBOOK_OUT", str(tmp_path))
    client = nbclient.NotebookClient(nb, timeout=TIMEOUT_S, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOK_DIR)}})
    t0 = time.perf_counter()
    client.execute()
    print(f"{path.name}: executed in {time.perf_counter() - t0:.0f} s")
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs
              if o.output_type == "error"]
    assert not errors
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code"
                 for o in c.outputs)
    assert images >= 2, f"{path.name}: expected inline figures, got {images}"
