"""The learner-neutral loop helpers: the same values as the plain loops, traced once."""

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.learners.rollout import batched_like, scan_prefix


def _step(_):
    def f(carry, x):
        carry = carry * 1.5 + x
        return carry, {"sum": carry.sum(), "row": jnp.stack([carry[0], x])}
    return f


def test_scan_prefix_is_the_scan_over_the_first_n_rows_then_nan():
    xs = jnp.arange(6, dtype=jnp.float32)
    c0 = jnp.array([1.0, -2.0, 0.5], jnp.float32)
    for n in (0, 2, 6, 9):
        carry, ys = jax.jit(lambda c, x, n: scan_prefix(_step([]), c, x, n,
                                                        {"sum": (), "row": (2,)}))(c0, xs, n)
        k = min(n, 6)
        ref_carry, ref = jax.lax.scan(_step([]), c0, xs[:k])
        np.testing.assert_array_equal(carry, ref_carry)
        np.testing.assert_array_equal(ys["sum"][:k], ref["sum"])
        np.testing.assert_array_equal(ys["row"][:k], ref["row"])
        assert np.isnan(ys["sum"][k:]).all() and np.isnan(ys["row"][k:]).all()
        assert ys["row"].shape == (6, 2)


def test_scan_prefix_under_vmap_with_a_shared_count_matches_each_run():
    c0 = jnp.array([[1.0, 2.0, 3.0], [0.0, -1.0, 4.0]], jnp.float32)  # two runs
    xs = jnp.arange(5, dtype=jnp.float32)
    run = jax.vmap(lambda c, n: scan_prefix(_step([]), c, xs, n, {"sum": (), "row": (2,)}),
                   in_axes=(0, None))
    carry, ys = jax.jit(run)(c0, 3)
    assert np.isnan(ys["sum"][:, 3:]).all()
    for g in range(2):
        one_carry, one = scan_prefix(_step([]), c0[g], xs, 3, {"sum": (), "row": (2,)})
        np.testing.assert_array_equal(carry[g], one_carry)
        np.testing.assert_array_equal(ys["sum"][g], one["sum"])


def test_batched_like_changes_no_value_nan_and_signed_zero_included():
    tree = {"a": jnp.array([np.nan, -0.0, 1.0]), "b": jnp.array(True)}
    out = batched_like(tree, jnp.array([np.nan, 2.0]))
    assert np.asarray(out["a"]).tobytes() == np.asarray(tree["a"]).tobytes()
    assert bool(out["b"])
