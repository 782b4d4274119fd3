"""A sweep's trained policies, exported with everything needed to act without the sweep.

Every finished sweep writes ``policies.msgpack`` and ``policies.json``
(:mod:`corerl_jax.sweep.export`); ``corerl_jax.load(out).policy(variant, seed)`` rebuilds
one run as a jitted deterministic CORE-RL policy (:mod:`.load`), the step the sweep's
evaluation takes (:mod:`.step`). Importing this package imports no jax.
"""

from __future__ import annotations

import importlib

_WHERE = {"Export": "corerl_jax.policies.load", "Policy": "corerl_jax.policies.load",
          "POLICIES_FILE": "corerl_jax.sweep.outdir", "POLICIES_META": "corerl_jax.sweep.outdir",
          "read_meta": "corerl_jax.sweep.export", "find_run": "corerl_jax.sweep.export"}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(_WHERE[name]), name)
    globals()[name] = value
    return value
