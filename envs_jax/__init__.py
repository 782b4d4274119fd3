"""Pure-JAX environments of the CORE-RL experiments, behind brax's ``Env`` interface.

``envs_jax.make("cartpole", masspole=0.2)`` builds an env; the same classes are
registered with brax (``brax.envs.get_environment("corerl_cartpole")``).
``envs_jax.make("car_following", data="generated", follower="replay", random_push=True)``
builds the car-following task (options and physical overrides as keyword arguments).
"""

from __future__ import annotations

import contextlib
import io

from envs_jax import car_following, cartpole, racecar
from envs_jax.base import PureEnv

_REGISTRY: dict[str, type[PureEnv]] = {
    "car_following": car_following.CarFollowingEnv,
    "cartpole": cartpole.CartPoleEnv,
    "racecar": racecar.RacecarEnv,
}


def names() -> list[str]:
    """Names accepted by :func:`make`."""
    return sorted(_REGISTRY)


def make(name: str, **param_overrides) -> PureEnv:
    """Build the environment ``name`` with some parameters (or options) overridden."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown env {name!r}; expected one of {names()}")
    return _REGISTRY[name](**param_overrides)


def _register_with_brax() -> None:
    with contextlib.redirect_stdout(io.StringIO()):  # mujoco prints about optional 'warp'
        from brax import envs as brax_envs
    for name, cls in _REGISTRY.items():
        brax_envs.register_environment(f"corerl_{name}", cls)


_register_with_brax()

__all__ = ["PureEnv", "car_following", "cartpole", "make", "names", "racecar"]
