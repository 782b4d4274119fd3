"""Drive a real TORCS (with the SCR server patch) from the host; see docs/torcs.md.

:mod:`.protocol` (the SCR messages, the racecar's observation and reward in NumPy),
:mod:`.client` (the UDP client), :mod:`.launcher` (starts and stops only its own server),
:mod:`.env` (a gymnasium-like env and host loops to evaluate and train DDPG) and
:mod:`.race` (a sweep's exported policies on a server). Importing this package imports no
jax, so ``python -m corerl_jax.torcs.race`` can refuse before anything is loaded.
"""

from __future__ import annotations

import importlib

_WHERE = {"ScrClient": "client", "ServerEvent": "client", "ServerLauncher": "launcher",
          "ServerStartError": "launcher", "TorcsEnv": "env", "evaluate": "env",
          "mixed_policy": "env", "train_ddpg": "env"}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    globals()[name] = value
    return value
