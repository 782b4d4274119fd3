"""The learners: DDPG (off-policy), PPO and TRPO (on-policy, sharing ``onpolicy``).

Every learner has the same interface, which the sweep relies on: ``init(key, hp)``,
``run_chunk(state, hp, prior, episodes, n_episodes)`` returning per-episode metrics,
``metric_names``, ``metric_shape(name)``, ``probe_states``, ``buffer_bytes()``.
"""

from __future__ import annotations

from corerl_jax.learners import ddpg, ppo, trpo
from corerl_jax.learners.hparams import build_hparams, hparam_names

__all__ = ["HPARAMS", "build_hparams", "hparam_names", "hparams_class"]

# The traced-hyperparameter dataclass of each algo.
HPARAMS = {"ddpg": ddpg.HParams, "ppo": ppo.HParams, "trpo": trpo.HParams}


def hparams_class(algo: str):
    """The traced-hyperparameter dataclass of ``algo`` (``ddpg``, ``ppo`` or ``trpo``)."""
    if algo not in HPARAMS:
        raise ValueError(f"unknown algo {algo!r}; expected one of {sorted(HPARAMS)}")
    return HPARAMS[algo]


