"""Control priors: one module per task, one protocol, built from the config by registry.

A prior is a pytree of parameters with a pure ``__call__(obs [obs_size]) -> [act_size]``
(:class:`Prior`), data to the compiled sweep. An env's ``envs_jax`` registry entry names
its kinds as ``kind -> "module:factory"`` import paths (so ``envs_jax`` imports nothing of
``corerl_jax``); a factory is ``(env, options: dict) -> prior``, and a user's own is named
as ``prior.kind: mypkg.mod:make_prior``.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import jax


@runtime_checkable
class Prior(Protocol):
    """What the learners call: a pytree (a ``flax.struct.dataclass``) with a pure ``__call__``."""

    def __call__(self, obs: jax.Array) -> jax.Array:
        """The prior's action ``[act_size]`` for one observation ``[obs_size]``."""
        ...


def cartpole_hinf(env, options: dict):
    """The paper's H-infinity cartpole prior."""
    from corerl_jax.priors.cartpole import cartpole_prior

    return cartpole_prior(kind="hinf", **options)


def cartpole_lqr(env, options: dict):
    """The LQR cartpole prior on the same crude model."""
    from corerl_jax.priors.cartpole import cartpole_prior

    return cartpole_prior(kind="lqr", **options)


def car_bang_bang(env, options: dict):
    """The paper's bang-bang car-following prior."""
    from corerl_jax.priors.car_following import make_car_prior

    return make_car_prior("bang_bang", **options)


def car_pd(env, options: dict):
    """The smooth PD car-following prior."""
    from corerl_jax.priors.car_following import make_car_prior

    return make_car_prior("pd", **options)


def racecar_pid(env, options: dict):
    """The TORCS PID prior with the reference gains."""
    from corerl_jax.priors.racecar import make_racecar_prior

    return make_racecar_prior(kind="pid", **options)


def __getattr__(name: str):
    # A cartpole or synthesis name asked of the package: say which module holds it.
    raise AttributeError(f"module 'corerl_jax.priors' has no attribute {name!r}; the"
                         " cartpole priors are in corerl_jax.priors.cartpole, the LQR /"
                         " H-infinity synthesis and LinearPrior in corerl_jax.priors.linear")
