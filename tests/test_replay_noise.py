import jax
import jax.numpy as jnp
import numpy as np
import pytest

from corerl_jax.learners import replay
from corerl_jax.learners.noise import ou_stationary_variance, ou_step


def _transition(i):
    f = jnp.float32(i)
    v = jnp.full((2,), f)
    return replay.Transition(v, v[:1], v[:1], v[:1], f, v + 1, jnp.float32(0))


def test_wraparound_and_size():
    buf = replay.init(_transition(0), capacity=5)
    add = jax.jit(replay.add)
    for i in range(1, 8):  # 7 writes into 5 slots
        buf = add(buf, _transition(i))
    assert int(buf.size) == 5 and int(buf.ptr) == 2
    # slots 0, 1 were overwritten by transitions 6, 7; slots 2..4 hold 3..5
    np.testing.assert_array_equal(buf.data.reward, [6, 7, 3, 4, 5])
    np.testing.assert_array_equal(buf.data.next_obs[:, 0], [7, 8, 4, 5, 6])


def test_masked_add_writes_nothing():
    buf = replay.init(_transition(0), capacity=4)
    buf = replay.add(buf, _transition(1))
    buf2 = replay.add(buf, _transition(9), valid=False)
    assert int(buf2.size) == 1 and int(buf2.ptr) == 1
    np.testing.assert_array_equal(buf2.data.reward, buf.data.reward)


def test_sampling_only_filled_slots():
    buf = replay.init(_transition(0), capacity=100)
    for i in range(1, 4):  # rewards 1, 2, 3 in slots 0..2; the rest are zeros
        buf = replay.add(buf, _transition(i))
    batch = replay.sample(buf, jax.random.PRNGKey(0), 2000)
    r = np.asarray(batch.reward)
    assert set(np.unique(r)) == {1.0, 2.0, 3.0}
    counts = np.bincount(r.astype(int))[1:]
    assert counts.min() > 550  # roughly uniform over the three filled slots
    # a sampled transition is a consistent row (obs and next_obs from the same write)
    np.testing.assert_array_equal(batch.next_obs[:, 0], batch.obs[:, 0] + 1)


def test_nbytes_matches_allocation():
    ex = _transition(0)
    buf = replay.init(ex, 10)
    assert replay.nbytes(ex, 10) == sum(x.nbytes for x in jax.tree.leaves(buf.data))
    with pytest.raises(ValueError, match="capacity"):
        replay.init(ex, 0)


def test_ou_noise_matches_analytic_stationary_variance():
    sigma, theta, dt = 0.3, 0.15, 0.01
    n_chains, n_steps = 4000, 3000  # 3000 steps = 4.5 relaxation times (1/(theta dt) = 667)

    def run(key):
        def body(x, k):
            x = ou_step(x, k, sigma, theta, dt)
            return x, None

        x, _ = jax.lax.scan(body, jnp.zeros(1), jax.random.split(key, n_steps))
        return x[0]

    xs = jax.jit(jax.vmap(run))(jax.random.split(jax.random.PRNGKey(0), n_chains))
    var_exact = ou_stationary_variance(sigma, theta, dt)
    # from x0 = 0 the variance after n steps is var * (1 - a^(2n)), a = 1 - theta dt
    expected = var_exact * (1 - (1 - theta * dt) ** (2 * n_steps))
    assert float(np.var(np.asarray(xs))) == pytest.approx(expected, rel=0.06)
    assert float(np.mean(np.asarray(xs))) == pytest.approx(0.0, abs=0.05)
    assert var_exact == pytest.approx(sigma**2 / (2 * theta), rel=0.01)
