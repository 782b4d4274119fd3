"""The env, the control prior(s) and the learner of a config, each checked before compiling."""

from __future__ import annotations

import jax
import numpy as np

import envs_jax
from corerl_jax import grid as grid_lib
from corerl_jax.config import Config, ConfigError


def make_env(cfg: Config) -> envs_jax.PureEnv:
    """The env of ``cfg.env`` (a registered name or ``module:Class``); ConfigError if bad."""
    from corerl_jax import extend

    return extend.make_env(cfg.env.name, cfg.env.params)


def make_prior(cfg: Config, env: envs_jax.PureEnv):
    """The control prior of ``cfg.prior`` by the env's registry or ``module:factory``, checked."""
    from corerl_jax import extend

    return extend.make_prior(cfg.env.name, env, cfg.prior.kind, cfg.prior.options)


def make_priors(cfg: Config, env: envs_jax.PureEnv, points: list) -> list | None:
    """One prior per axis point when ``sweep.axes`` has ``prior.*`` keys, else None.

    One synthesis per distinct value set; a value that cannot be built, or priors whose
    pytrees differ in structure or shapes, is a ConfigError naming the key and value.
    """
    keys = grid_lib.prior_keys(cfg)
    if not keys:
        return None
    from corerl_jax import extend

    built: dict[tuple, object] = {}
    out = []
    for point in points:
        values = tuple((k, point[k]) for k in keys)
        if values not in built:
            options = {**cfg.prior.options, **{k.partition(".")[2]: v for k, v in values}}
            try:
                built[values] = extend.make_prior(cfg.env.name, env, cfg.prior.kind, options)
            except ConfigError as e:
                where = ", ".join(f"{k}={v:g}" for k, v in values)
                raise ConfigError(f"sweep.axes: the prior at {where} cannot be built: {e}"
                                  ) from None
        out.append(built[values])
    shapes = [jax.tree.map(np.shape, p) for p in out]
    for p, shape in zip(points, shapes, strict=True):
        if shape != shapes[0]:
            raise ConfigError(f"sweep.axes: the prior at {grid_lib.point_label(p)} has another"
                              f" structure than at {grid_lib.point_label(points[0])}")
    return out


def make_agent(cfg: Config, env: envs_jax.PureEnv):
    """The learner of ``cfg.algo`` on its struct.

    A field the learner compiles out at 0 (``ZERO_COMPILES_OUT``) holds its largest value
    over the grid, so it stays compiled in when any run uses it.
    """
    from corerl_jax.learners import LEARNERS

    learner = cfg.learner
    for name in getattr(type(learner), "ZERO_COMPILES_OUT", ()):
        values = cfg.sweep.axes.get(f"{cfg.algo}.{name}", (getattr(learner, name),))
        learner = learner.replace(**{name: max(values)})
    agent = LEARNERS[cfg.algo](env, learner, eval_every=cfg.sweep.eval_every)
    region = certified_region(cfg)
    if region is not None:
        agent.with_region(region)
    return agent


def certified_region(cfg: Config):
    """The certified set of λ_floor and the safe set (:class:`~corerl_jax.learners.region.
    Region`) when the grid has a certified variant, else None: only then does results.csv
    get ``cert_set_frac`` and ``safe_set_frac``, so every other sweep keeps its columns."""
    from corerl_jax.mixing import rules as rules_lib

    specs = [s for s in grid_lib.rule_specs(cfg) if rules_lib.get(s).name == "certified"]
    if not specs:
        return None
    from corerl_jax.stability.floor import certified_region as region_of

    _, c = grid_lib.rule_constants(cfg, specs[0], {})
    return region_of(cfg, c.floor, c.safe)
