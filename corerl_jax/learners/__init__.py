"""The learners: DDPG (off-policy), PPO and TRPO (on-policy, sharing ``onpolicy``).

Every learner has the same interface, which the sweep relies on: ``init(key, hp)``,
``run_chunk(state, hp, prior, episodes, n_episodes)`` returning per-episode metrics,
``metric_names``, ``metric_shape(name)``, ``probe_states``, ``buffer_bytes()``.
"""

from __future__ import annotations


def hparams_class(algo: str):
    """The traced-hyperparameter dataclass of ``algo`` (``ddpg``, ``ppo`` or ``trpo``)."""
    if algo == "ddpg":
        from corerl_jax.learners.ddpg import HParams
    elif algo == "ppo":
        from corerl_jax.learners.ppo import HParams
    elif algo == "trpo":
        from corerl_jax.learners.trpo import HParams
    else:
        raise ValueError(f"unknown algo {algo!r}; expected ddpg, ppo or trpo")
    return HParams
