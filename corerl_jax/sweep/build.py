"""The env, the control prior(s) and the learner of a config, each checked before compiling."""

from __future__ import annotations

import jax
import numpy as np

import envs_jax
from corerl_jax import grid as grid_lib
from corerl_jax.config import Config, ConfigError


def make_env(cfg: Config) -> envs_jax.PureEnv:
    """The env of ``cfg.env`` (a registered name or ``module:Class``), checked.

    A bad name, path, class or parameter is a ConfigError (``corerl_jax.extend``).
    """
    from corerl_jax import extend

    return extend.make_env(cfg.env.name, cfg.env.params)


def make_prior(cfg: Config, env: envs_jax.PureEnv):
    """The control prior of ``cfg.prior``: the factory the env's registry entry names.

    ``prior.kind`` is one of ``envs_jax.prior_kinds(env name)`` or ``module:factory``;
    errors are ConfigErrors before compiling (``corerl_jax.extend.make_prior``).
    """
    from corerl_jax import extend

    return extend.make_prior(cfg.env.name, env, cfg.prior.kind, cfg.prior.options)


def make_priors(cfg: Config, env: envs_jax.PureEnv, points: list) -> list | None:
    """One prior per axis point when ``sweep.axes`` has ``prior.*`` keys, else None.

    Each is ``make_prior`` with the point's values in ``prior.options`` (one synthesis per
    distinct value set). A value that cannot be built, or priors whose pytrees differ in
    structure or shapes, is a ConfigError naming the key and value, before compiling.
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
    """The learner of ``cfg.algo``, built on its struct (``cfg.learner``).

    A field the learner compiles out at 0 (the struct's ``ZERO_COMPILES_OUT``: PPO's
    ``max_grad_norm``) holds its largest value over the grid's axis, so that it stays
    compiled in when any run uses it.
    """
    from corerl_jax.learners import LEARNERS

    learner = cfg.learner
    for name in getattr(type(learner), "ZERO_COMPILES_OUT", ()):
        values = cfg.sweep.axes.get(f"{cfg.algo}.{name}", (getattr(learner, name),))
        learner = learner.replace(**{name: max(values)})
    return LEARNERS[cfg.algo](env, learner, eval_every=cfg.sweep.eval_every)
