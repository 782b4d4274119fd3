"""The documentation site's hook (docs/hooks.py): what it includes and how it fixes links.

``mkdocs build --strict`` itself runs in ``.ci/run``; these check the pieces it relies on.
"""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


@pytest.fixture(scope="module")
def hooks():
    pytest.importorskip("mkdocs")
    spec = importlib.util.spec_from_file_location("docs_hooks", DOCS / "hooks.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_tables_are_read_from_their_generated_block(hooks):
    readme = (ROOT / "README.md").read_text()
    results = hooks.read_block(readme, "results-table")
    assert results.startswith("| study |") and results.count("\n") > 10
    assert hooks.read_block(readme, "performance-table").startswith("Measured by")
    assert hooks.read_block(readme, "no-such-table") is None


def test_links_leaving_docs_become_paths_and_broken_ones_stay(hooks):
    text = ("[memory.md](../benchmarks/results/memory.md) [the sweep](sweep.md#outputs)"
            " [nb](../notebooks/01_quickstart.ipynb) [gone](../benchmarks/nope.md)"
            " [web](https://example.org/x.md)")
    fixed = hooks.fix_links(text, DOCS, Path("."), DOCS)
    assert fixed == ("`benchmarks/results/memory.md` [the sweep](sweep.md#outputs)"
                     " [nb](notebooks/01_quickstart.ipynb) [gone](../benchmarks/nope.md)"
                     " [web](https://example.org/x.md)")
    # the README's links, included into docs/index.md, are read from the repository root
    assert hooks.fix_links("[d](docs/sweep.md)", ROOT, Path("."), DOCS) == "[d](sweep.md)"
