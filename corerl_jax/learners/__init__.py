"""The learners: DDPG, TD3 and SAC (off-policy, sharing ``offpolicy``), PPO and TRPO
(on-policy, sharing ``onpolicy``).

Each has one struct (its config section, static sizes and traced hyperparameters, from
``create(**section)``) and the interface the sweep relies on: ``Learner(env, config,
eval_every=...)``, ``init``, ``run_chunk``, ``metric_names``, ``metric_shape``,
``probe_states``, ``buffer_bytes``.
"""

from __future__ import annotations

from corerl_jax.learners import ddpg, ppo, sac, td3, trpo

__all__ = ["CONFIGS", "LEARNERS", "config_class", "hparam_names", "hparams"]

# The struct (config section + static sizes + traced hyperparameters) of each algo ...
CONFIGS = {"ddpg": ddpg.DDPGConfig, "td3": td3.TD3Config, "sac": sac.SACConfig,
           "ppo": ppo.PPOConfig, "trpo": trpo.TRPOConfig}
# ... and the learner that consumes it.
LEARNERS = {"ddpg": ddpg.DDPG, "td3": td3.TD3, "sac": sac.SAC, "ppo": ppo.PPO,
            "trpo": trpo.TRPO}


def config_class(algo: str):
    """The struct of ``algo`` (``ddpg``, ``td3``, ``sac``, ``ppo`` or ``trpo``)."""
    if algo not in CONFIGS:
        raise ValueError(f"unknown algo {algo!r}; expected one of {sorted(CONFIGS)}")
    return CONFIGS[algo]


def hparam_names(cls) -> tuple[str, ...]:
    """The traced fields of a learner struct, flat: its own, then its mixing section's."""
    from corerl_jax.fields import traced_names
    from corerl_jax.mixing import Mixing

    return (*(n for n in traced_names(cls) if n != "mixing"), *Mixing.traced_names())


def hparams(config, **values):
    """A single run's ``hp``: ``config`` with traced values replaced by flat name (ValueError)."""
    from corerl_jax import fields
    from corerl_jax.fields import as_arrays
    from corerl_jax.mixing import Mixing

    mixed = set(Mixing.traced_names())
    own = set(hparam_names(type(config))) - mixed
    unknown = sorted(set(values) - own - mixed)
    if unknown:
        raise ValueError(f"{type(config).__name__}: unknown traced field(s) {unknown};"
                         f" expected some of {sorted(own | mixed)}")
    for name in getattr(type(config), "ZERO_COMPILES_OUT", ()):
        if getattr(config, name) == 0 and values.get(name, 0) != 0:
            raise ValueError(f"{type(config).__name__}.{name}: a learner built on this config"
                             f" (its {name} 0) has what {name} switches on compiled out, so"
                             f" {name}={values[name]} cannot take effect; build the learner"
                             f" and these hparams on a config with {name}={values[name]}")
    flags = fields.flag_names(Mixing)
    mixing = config.mixing.replace(**{k: bool(v) if k in flags else v
                                      for k, v in values.items() if k in mixed})
    return as_arrays(config.replace(mixing=mixing,
                                    **{k: v for k, v in values.items() if k in own}))
