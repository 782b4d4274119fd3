"""A user's module that registers its env under a name (``--import tests.byo_register``)."""

import envs_jax
from tests.byo_system import TorquePendulum, make_prior

envs_jax.register("byo_registered_pendulum", TorquePendulum, priors={"pd": make_prior},
                  overwrite=True)
