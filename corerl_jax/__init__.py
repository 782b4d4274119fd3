"""CORE-RL experiments in JAX: ``corerl_jax.run(config, **overrides) -> Results``.

    import corerl_jax
    res = corerl_jax.run("configs/cartpole_ddpg_cpu.yaml", seeds=2, lams=[0, 4], episodes=30)
    res.results, res.summary  # pandas DataFrames of results.csv and summary.csv

``corerl_jax.load(out_dir)`` reads a finished or running sweep (:mod:`corerl_jax.api`).
``config`` may name a packaged config (``corerl-sweep --list-configs``) instead of a path.
Importing this package imports nothing else (no jax): names load on first use.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
import typing
from pathlib import Path

if typing.TYPE_CHECKING:  # for type checkers and the API reference; loaded lazily below
    from corerl_jax.api import Results, load, run

_API = ("run", "load", "Results")

__all__ = ["Results", "__version__", "load", "run"]  # _API and the version


def _version() -> str:
    """This code's version: a checkout's pyproject.toml (what the files are, even when an
    older install's metadata is on the path), else the installed distribution's."""
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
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


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(f"{__name__}.api"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
