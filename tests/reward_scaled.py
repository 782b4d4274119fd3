"""The cartpole with its reward multiplied by a constant, registered as ``cartpole_x<k>``.

Nothing about the control problem changes, only the reward's units: what a scale-free λ
rule must not notice (``tests/test_lambda_rules.py``). Import this module (``--import
tests.reward_scaled``) to register ``cartpole_x0.1``, ``cartpole_x1`` and ``cartpole_x10``.
"""

import envs_jax
from envs_jax.cartpole import CartPoleEnv

SCALES = (0.1, 1.0, 10.0)


def scaled_class(k: float) -> type:
    """A :class:`CartPoleEnv` whose reward is ``k`` times the paper's."""

    class Scaled(CartPoleEnv):
        def reward(self, x, u, x_next):
            return k * super().reward(x, u, x_next)

    Scaled.__name__ = Scaled.__qualname__ = f"CartPoleX{k:g}".replace(".", "_")
    return Scaled


def name(k: float) -> str:
    """The registered name of scale ``k``: ``cartpole_x10``."""
    return f"cartpole_x{k:g}"


for _k in SCALES:
    envs_jax.register(name(_k), scaled_class(_k), priors=envs_jax.entry("cartpole").priors,
                      overwrite=True)
