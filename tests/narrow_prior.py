"""A prior that saturates below the motor, for the certificate's tests: the cartpole's
H-infinity gain clipped at ``options.u_max`` (default 2 N), below the env's force bound
(a config's ``env.params.force_mag``), with the design model's error as
``options.model_error`` (default: none, the true simulator alone)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from corerl_jax.priors.feedback import LinearFeedback


@struct.dataclass
class NarrowPrior:
    """``u = clip(K obs, -u_max, u_max)``, a ``priors.feedback`` linear law."""

    K: jax.Array
    u_max: jax.Array
    model_error: tuple | None = struct.field(pytree_node=False, default=None)

    def __call__(self, obs):
        return jnp.clip(jnp.matmul(self.K, obs, precision=jax.lax.Precision.HIGHEST),
                        -self.u_max, self.u_max)

    def linear_feedback(self):
        K = np.asarray(self.K, np.float64)
        u = np.asarray(self.u_max, np.float64)
        return LinearFeedback(K=K, obs0=np.zeros(K.shape[1]), u0=np.zeros(K.shape[0]),
                              low=-u, high=u, model_error=self.model_error)


def narrow_hinf(env, options: dict) -> NarrowPrior:
    """The config factory (``prior.kind: tests.narrow_prior:narrow_hinf``)."""
    from corerl_jax.priors import cartpole

    d = cartpole.cartpole_hinf_design(cartpole.DEFAULT_MODEL_ERROR)
    me = options.get("model_error")
    return NarrowPrior(K=jnp.asarray(d.K, jnp.float32),
                       u_max=jnp.full((1,), float(options.get("u_max", 2.0)), jnp.float32),
                       model_error=None if me is None else (float(me), float(me)))
