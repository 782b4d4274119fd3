"""The docstrings of the two packages: present, short, and citing only paths that exist.

Every public function, method and class has a docstring (public: a name not starting with
``_`` at module level or in a class body; nested helpers are exempt). Docstrings take at
most :data:`MAX_DOC_SHARE` of the library's lines: they give a contract and a reason, and
history belongs in commit messages. Every repository path a docstring cites exists. The
scans are pure ``ast`` (nothing is imported, no jax), so they are fast.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("corerl_jax", "envs_jax")
MAX_DOC_SHARE = 0.15  # of corerl_jax's lines

# What a docstring cites: a path under one of the repository's top folders, a Markdown
# file by name (at the top or in docs/), or a path that climbs out (``../``, never valid).
CITED = re.compile(r"(?<![\w./~-])(\.\./[\w./-]*\w|(?:docs|benchmarks|tests|configs|notebooks"
                   r"|envs_jax|corerl_jax|scripts)/[\w.*<>/-]*[\w*/]|[\w-]+\.md)\b")


def undocumented(path: Path, root: Path = ROOT) -> list[str]:
    """``path:line:Qualified.name`` of the public definitions in ``path`` without a docstring."""
    missing = []

    def visit(body, prefix=""):
        for node in body:
            if (isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef)
                    and not node.name.startswith("_") and not ast.get_docstring(node)):
                missing.append(f"{path.relative_to(root)}:{node.lineno}:{prefix}{node.name}")
            if isinstance(node, ast.ClassDef):
                visit(node.body, f"{prefix}{node.name}.")

    visit(ast.parse(path.read_text(), filename=str(path)).body)
    return missing


def test_the_scan_sees_both_packages():
    files = [p for pkg in PACKAGES for p in (ROOT / pkg).rglob("*.py")]
    assert {p.relative_to(ROOT).parts[0] for p in files} == set(PACKAGES)


def test_every_public_function_and_class_has_a_docstring():
    missing = [m for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))
               for m in undocumented(p)]
    assert not missing, (f"{len(missing)} public function(s)/class(es) without a docstring"
                         " (say what it is for and the array shapes):\n" + "\n".join(missing))


def test_the_scan_catches_a_missing_docstring(tmp_path):
    src = tmp_path / "m.py"
    src.write_text('def f():\n    """Doc."""\n\n\nclass C:\n    def g(self):\n        pass\n\n'
                   "    def _h(self):\n        pass\n\n\ndef _private():\n    def nested():\n"
                   "        pass\n")
    assert undocumented(src, root=tmp_path) == ["m.py:5:C", "m.py:6:C.g"]


def docstrings(path: Path):
    """``(node, docstring)`` of the module, every class and every function in ``path``."""
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if (body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant)
                    and isinstance(body[0].value.value, str)):
                yield body[0], body[0].value.value


def doc_share(paths) -> tuple[int, int]:
    """``(docstring lines, all lines)`` of ``paths``: each docstring's line span counts."""
    doc = total = 0
    for p in paths:
        total += p.read_text().count("\n") + 1
        doc += sum(d.end_lineno - d.lineno + 1 for d, _ in docstrings(p))
    return doc, total


def missing_citations(path: Path, root: Path = ROOT) -> list[str]:
    """``path:line: cited`` for each path cited in ``path``'s docstrings that does not exist."""
    missing = []
    for node, text in docstrings(path):
        for cited in CITED.findall(text):
            name = cited.rstrip("/")
            where = [root] if "/" in name else [root, root / "docs"]
            if name.startswith("../") or not any(any(base.glob(name)) for base in where):
                missing.append(f"{path.relative_to(root)}:{node.lineno}: {cited}")
    return missing


def test_docstrings_are_at_most_15_percent_of_the_library():
    paths = sorted((ROOT / "corerl_jax").rglob("*.py"))
    doc, total = doc_share(paths)
    per_file = sorted(((doc_share([p])[0], p.relative_to(ROOT)) for p in paths), reverse=True)
    assert doc <= MAX_DOC_SHARE * total, (
        f"docstrings are {doc / total:.1%} of corerl_jax ({doc} of {total} lines), more than"
        f" {MAX_DOC_SHARE:.0%}: say the contract and the reason, cut the history and what the"
        " code says. Most docstring lines: "
        + ", ".join(f"{p} {n}" for n, p in per_file[:8]))


def test_the_share_counts_docstring_lines_only(tmp_path):
    src = tmp_path / "m.py"
    src.write_text('"""Module.\n\nMore.\n"""\n\n\ndef f():\n    """One line."""\n'
                   "    # a comment\n    return 1\n")
    assert doc_share([src]) == (5, 11)


def test_every_path_a_docstring_cites_exists():
    missing = [m for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))
               for m in missing_citations(p)]
    assert not missing, ("docstrings cite paths that are not in the repository (cite only"
                         " what a user has):\n" + "\n".join(missing))


def test_the_citation_check_catches_a_missing_path(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "guide.md").write_text("")
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "a_cpu.yaml").write_text("")
    src = tmp_path / "m.py"
    src.write_text('"""See docs/guide.md, guide.md, configs/*_cpu.yaml and OUT/x.md.\n\n'
                   'Not ../notes.md, nor docs/gone.md."""\n')
    assert missing_citations(src, root=tmp_path) == ["m.py:1: ../notes.md",
                                                     "m.py:1: docs/gone.md"]
