import jax
import jax.numpy as jnp
import numpy as np
import pytest

from corerl_jax import config as config_lib
from corerl_jax.config import ConfigError
from corerl_jax.mixing import adaptive_lambda, mix, mix_weights


def test_lambda_zero_gives_rl_and_huge_lambda_gives_prior():
    u_rl, u_prior = jnp.array([3.0, -1.0]), jnp.array([-7.0, 2.0])
    np.testing.assert_array_equal(mix(u_rl, u_prior, 0.0), u_rl)
    np.testing.assert_allclose(mix(u_rl, u_prior, 1e8), u_prior, rtol=1e-6)
    np.testing.assert_array_equal(mix(u_rl, u_prior, jnp.inf), u_prior)


def test_paper_formula_and_gradient_is_one_over_one_plus_lambda():
    for lam in [0.0, 0.5, 4.0, 16.0]:
        u = mix(jnp.array([2.0]), jnp.array([10.0]), lam)
        assert float(u[0]) == pytest.approx(2.0 / (1 + lam) + lam / (1 + lam) * 10.0, rel=1e-6)
        g_rl = jax.grad(lambda a, lam=lam: mix(a, jnp.array([10.0]), lam)[0])(jnp.array([2.0]))
        g_pr = jax.grad(lambda b, lam=lam: mix(jnp.array([2.0]), b, lam)[0])(jnp.array([10.0]))
        assert float(g_rl[0]) == pytest.approx(1 / (1 + lam), rel=1e-6)
        assert float(g_pr[0]) == pytest.approx(lam / (1 + lam), rel=1e-6)
    w_rl, w_pr = mix_weights(jnp.array(3.0))
    assert float(w_rl + w_pr) == pytest.approx(1.0)


def test_vmap_over_lambda_equals_python_loop():
    lams = jnp.array([0.0, 1.0, 2.0, 4.0, 8.0, 16.0])
    u_rl, u_prior = jnp.array([1.5]), jnp.array([-4.0])
    batched = jax.vmap(mix, in_axes=(None, None, 0))(u_rl, u_prior, lams)
    loop = jnp.stack([mix(u_rl, u_prior, lam) for lam in lams])
    np.testing.assert_allclose(batched, loop, rtol=1e-7)
    td = jnp.array([0.0, 0.1, 5.0])
    b = jax.vmap(adaptive_lambda, in_axes=(0, None, None))(td, 15.0, 0.3)
    np.testing.assert_allclose(b, [adaptive_lambda(t, 15.0, 0.3) for t in td], rtol=1e-7)


def test_adaptive_lambda_formula_and_range():
    assert float(adaptive_lambda(0.0, 15.0, 0.3)) == 0.0
    assert float(adaptive_lambda(-2.0, 15.0, 0.3)) == pytest.approx(15 * (1 - np.exp(-0.6)))
    assert float(adaptive_lambda(1e6, 15.0, 0.3)) == pytest.approx(15.0)
    td = jnp.linspace(0, 50, 101)
    lam = adaptive_lambda(td, 15.0, 0.3)
    assert np.all(np.diff(np.asarray(lam)) >= 0)  # larger TD error -> lean on the prior


def test_bad_lambda_and_shapes_are_clear_errors():
    for bad, why in [(-1.0, "expected a value >= 0"), (float("nan"), "expected a finite"),
                     (float("inf"), "expected a finite"), ("x", "expected a number")]:
        with pytest.raises(ConfigError, match=r"sweep.lams\[2\]: " + why):
            config_lib.from_dict({"sweep": {"lams": [0, 1, bad]}})
    with pytest.raises(ValueError, match="u_prior shape"):
        mix(jnp.zeros(2), jnp.zeros(1), 1.0)
    with pytest.raises(ValueError, match="lam must be a scalar"):
        mix(jnp.zeros(1), jnp.zeros(1), jnp.zeros(3))
