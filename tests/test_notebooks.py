"""Execute every tutorial notebook top to bottom in fast mode (``FAST = True``).

Excluded from the default run (minutes per notebook); run them with

    python -m pytest -q -m notebooks

Outputs go to a temporary folder (``CORERL_NOTEBOOK_OUT``), not to ``runs/``.
"""

from __future__ import annotations

import time
from pathlib import Path

import pytest

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("[0-9]*.ipynb"))
TIMEOUT_S = 1800  # per cell; a fast-mode notebook takes minutes in all


def test_notebooks_found():
    assert {"01", "02", "03", "04", "05", "06"} <= {p.name[:2] for p in NOTEBOOKS}, NOTEBOOKS


@pytest.mark.notebooks
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_runs_in_fast_mode(path: Path, tmp_path: Path, monkeypatch) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    # committed as the repository wants them: fast mode, no outputs
    assert any(c.source.strip() == "FAST = True" or c.source.startswith("FAST = True  #")
               for c in code), f"{path.name}: no 'FAST = True' cell"
    assert all(not c.outputs and c.execution_count is None for c in code), \
        f"{path.name}: outputs are not cleared (run notebooks/build_notebooks.py)"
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
