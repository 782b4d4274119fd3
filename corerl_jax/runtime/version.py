"""The package's version (``--version``, meta.json, the program key); it imports nothing of
the project, so that any module may ask it without an import circle."""

from __future__ import annotations

import importlib.metadata
import re
from pathlib import Path


def _version() -> str:
    """This code's version: a checkout's pyproject.toml (what the files are, even when an
    older install's metadata is on the path), else the installed distribution's."""
    pyproject = Path(__file__).resolve().parents[2] / "pyproject.toml"
    if pyproject.is_file():
        text = pyproject.read_text()
        found = re.search(r'^version\s*=\s*"([^"]+)"', text, re.M)
        if found and re.search(r'^name\s*=\s*"corerl-jax"', text, re.M):
            return found.group(1)
    try:
        return importlib.metadata.version("corerl-jax")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


__version__ = _version()
