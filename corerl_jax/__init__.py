"""CORE-RL experiments in JAX: ``corerl_jax.run(config, **overrides) -> Results``.

    import corerl_jax
    res = corerl_jax.run("cartpole_ddpg_cpu", seeds=2, lams=[0, 4], episodes=30)
    res.results, res.summary  # pandas DataFrames of results.csv and summary.csv

``corerl_jax.load(out_dir)`` reads a finished or running sweep (:mod:`corerl_jax.api`).
``config`` may name a packaged config (``corerl-sweep --list-configs``) instead of a path.
Importing this package imports nothing else (no jax): names load on first use.
"""

from __future__ import annotations

import importlib
import typing

from corerl_jax.version import __version__

if typing.TYPE_CHECKING:  # for type checkers and the API reference; loaded lazily below
    from corerl_jax.api import Results, load, run

_API = ("run", "load", "Results")

__all__ = ["Results", "__version__", "load", "run"]  # _API and the version


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(f"{__name__}.api"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
