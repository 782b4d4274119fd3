"""CORE-RL experiments in JAX: ``corerl_jax.run(config, **overrides) -> Results``.

    import corerl_jax
    res = corerl_jax.run("configs/cartpole_ddpg_cpu.yaml", seeds=2, lams=[0, 4], episodes=30)
    res.results, res.summary  # pandas DataFrames of results.csv and summary.csv

``corerl_jax.load(out_dir)`` reads a finished or running sweep (:mod:`corerl_jax.api`).
Importing this package imports nothing else (no jax): names load on first use.
"""

from __future__ import annotations

import importlib

_API = ("run", "load", "Results")

__all__ = list(_API)


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(f"{__name__}.api"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
