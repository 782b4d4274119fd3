"""Control priors: one module per task, one protocol, built from the config by registry.

A prior is a pytree of parameters (array leaves) with a pure ``__call__(obs [obs_size]) ->
action [act_size]`` (:class:`Prior`). It is data to the compiled sweep: vmapped over a batch
of observations, and stacked and vmapped over runs when a ``prior.*`` axis varies it.

- :mod:`.linear`: the saturated linear law :class:`~.linear.LinearPrior` and the synthesis
  it shares with other tasks (LQR gain, H-infinity Riccati and gamma bisection);
- :mod:`.cartpole`: the paper's LQR / H-infinity priors on a crude cartpole model;
- :mod:`.car_following`: the bang-bang and PD priors of the car-following task;
- :mod:`.racecar`: the TORCS PID prior;
- :mod:`.from_sim`: LQR / H-infinity priors synthesized from any env's own simulator.

Which kinds an env accepts is said by its ``envs_jax`` registry entry, ``kind ->
"module:factory"`` (an import path, so ``envs_jax`` imports nothing of ``corerl_jax``); a
factory is ``(env, options: dict) -> prior``. The built-in tasks' factories are the
functions below; ``lqr_from_sim`` / ``hinf_from_sim`` (every env) live in :mod:`.from_sim`;
a user's own is named in a config as ``prior.kind: mypkg.mod:make_prior``.
``corerl_jax.extend.make_prior`` resolves and checks one, and ``corerl_jax.sweep.make_priors``
builds one per point of a ``prior.OPTION`` axis.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import jax


@runtime_checkable
class Prior(Protocol):
    """What the learners call: a pytree of parameters with a pure ``__call__``.

    Write one as a ``flax.struct.dataclass`` with array fields, so that it can be an
    argument of a jitted program (``corerl_jax.extend.check_prior`` checks this).
    """

    def __call__(self, obs: jax.Array) -> jax.Array:
        """The prior's action ``[act_size]`` for one observation ``[obs_size]``."""
        ...


def cartpole_hinf(env, options: dict):
    """The paper's H-infinity cartpole prior (``cartpole.cartpole_prior(kind="hinf")``)."""
    from corerl_jax.priors.cartpole import cartpole_prior

    return cartpole_prior(kind="hinf", **options)


def cartpole_lqr(env, options: dict):
    """The LQR cartpole prior on the same crude model (``cartpole.cartpole_prior("lqr")``)."""
    from corerl_jax.priors.cartpole import cartpole_prior

    return cartpole_prior(kind="lqr", **options)


def car_bang_bang(env, options: dict):
    """The paper's bang-bang car-following prior (``car_following.make_car_prior``)."""
    from corerl_jax.priors.car_following import make_car_prior

    return make_car_prior("bang_bang", **options)


def car_pd(env, options: dict):
    """The smooth PD car-following prior (``car_following.make_car_prior("pd")``)."""
    from corerl_jax.priors.car_following import make_car_prior

    return make_car_prior("pd", **options)


def racecar_pid(env, options: dict):
    """The TORCS PID prior with the reference gains (``racecar.make_racecar_prior``)."""
    from corerl_jax.priors.racecar import make_racecar_prior

    return make_racecar_prior(kind="pid", **options)


def __getattr__(name: str):
    # The flat module this package replaced exported the cartpole's names; say where they are.
    raise AttributeError(f"module 'corerl_jax.priors' has no attribute {name!r}; the"
                         " cartpole priors are in corerl_jax.priors.cartpole, the LQR /"
                         " H-infinity synthesis and LinearPrior in corerl_jax.priors.linear")
