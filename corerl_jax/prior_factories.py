"""The built-in envs' priors as factories ``(env, options) -> prior pytree``.

``envs_jax``'s registry names these by import path (``"corerl_jax.prior_factories:
cartpole_hinf"``), so the env registry says which priors an env accepts and this module is
the one small place that knows where each prior's synthesis lives (``priors``,
``car_priors``, ``racecar_prior``). A user's own factory has the same signature and is
named in a config as ``prior.kind: mypkg.mod:make_prior``.
"""

from __future__ import annotations


def cartpole_hinf(env, options: dict):
    """The paper's H-infinity cartpole prior (``priors.cartpole_prior(kind="hinf")``)."""
    from corerl_jax import priors

    return priors.cartpole_prior(kind="hinf", **options)


def cartpole_lqr(env, options: dict):
    """The LQR cartpole prior on the same crude model (``priors.cartpole_prior("lqr")``)."""
    from corerl_jax import priors

    return priors.cartpole_prior(kind="lqr", **options)


def car_bang_bang(env, options: dict):
    """The paper's bang-bang car-following prior (``car_priors.make_car_prior``)."""
    from corerl_jax.car_priors import make_car_prior

    return make_car_prior("bang_bang", **options)


def car_pd(env, options: dict):
    """The smooth PD car-following prior (``car_priors.make_car_prior("pd")``)."""
    from corerl_jax.car_priors import make_car_prior

    return make_car_prior("pd", **options)


def racecar_pid(env, options: dict):
    """The TORCS PID prior with the reference gains (``racecar_prior.make_racecar_prior``)."""
    from corerl_jax.racecar_prior import make_racecar_prior

    return make_racecar_prior(kind="pid", **options)
