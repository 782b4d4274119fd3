"""Every public function, method and class of the two packages has a docstring.

Public: a name not starting with ``_`` at module level or in a class body (nested helper
functions are exempt). The scan is pure ``ast`` (nothing is imported, no jax), so it is
fast; a failure lists ``path:line:Qualified.name`` of each undocumented definition.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("corerl_jax", "envs_jax")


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
