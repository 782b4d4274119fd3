"""``lam_sat_frac``: the share of steps the adaptive λ spent at >= 0.9 lam_max; NaN for a
fixed λ, which never reads lam_max (a fixed λ = 16 with lam_max 15 once reported 1.0)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax.learners import episode


@pytest.mark.parametrize(("adaptive", "lams", "expected"), [
    (False, [16.0, 16.0, 16.0], np.nan),  # above 0.9 lam_max, but not the rule's doing
    (False, [0.0, 0.0, 0.0], np.nan),
    (True, [14.0, 10.0, 15.0], 2 / 3),  # 14 and 15 >= 13.5; 10 is not
    (True, [10.0, 10.0, 10.0], 0.0),
])
def test_lam_sat_frac_counts_adaptive_saturation_only(adaptive, lams, expected):
    env = envs_jax.make("cartpole")
    x = jnp.zeros(4)
    u = jnp.zeros(1)

    @jax.jit
    def run(lams):
        acc = episode.init(env, x)
        for t in range(3):
            acc = episode.update(
                acc, env, alive=jnp.bool_(True), t=t, reward=jnp.float32(1.0), lam=lams[t],
                td=jnp.float32(0.0), lam_max=jnp.float32(15.0), adaptive=jnp.bool_(adaptive),
                u_rl=u, u_prior=u, low=env.action_low, high=env.action_high, state=x,
                action=u, next_state=x)
        return episode.finalize(acc, prior_return=jnp.float32(0.0), prior_stats=acc["stats"],
                                eval_return=jnp.float32(0.0), is_diverged=jnp.bool_(False),
                                probe_u_mix=jnp.zeros((1, 1)))

    m = run(jnp.asarray(lams, jnp.float32))
    np.testing.assert_allclose(m["lam_sat_frac"], expected, rtol=1e-6)
    np.testing.assert_allclose(m["lam_mean"], np.mean(lams), rtol=1e-6)
