"""The XLA:CPU workarounds (envs_jax/xla_cpu.py): CPU-only, bit-neutral, removable as a unit.

jax.export lowers for a platform without its hardware, so the CUDA programs are checked
here on the CPU: they must hold no identity product (a GPU runs it at TF32 and rounds).
"""

import threading
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from envs_jax import xla_cpu
from envs_jax.xla_cpu import computed_once, normal_once, unrolled_threefry

KEY = jax.ShapeDtypeStruct((2,), jnp.uint32)  # a raw PRNGKey


def _uses_both(key):
    x = computed_once(jax.random.uniform(key, (5,)))
    return x[None, :] + normal_once(jax.random.fold_in(key, 1), (3, 5))


def _exported(fn, platform, *specs):
    return jax.export.export(jax.jit(fn), platforms=[platform])(*specs).mlir_module()


def test_exported_for_cuda_there_is_no_identity_product():
    cartpole = envs_jax.make("cartpole")  # its start state is computed_once
    for fn in (_uses_both, cartpole.reset):
        assert "dot_general" not in _exported(fn, "cuda", KEY)
        assert "dot_general" in _exported(fn, "cpu", KEY)  # the CPU keeps the workaround
    batched = jax.ShapeDtypeStruct((4, 2), jnp.uint32)
    assert "dot_general" not in _exported(jax.vmap(_uses_both), "cuda", batched)


def test_switched_off_the_programs_compute_the_same_bits(monkeypatch):
    keys = jax.random.split(jax.random.PRNGKey(3), 8)
    # (the racecar's and car following's draws: tests/test_racecar.py, _uses_both)
    starts = {"cartpole": envs_jax.make("cartpole").sample_initial_state}

    def run():  # fresh functions: jax caches traces by function
        out = {n: jax.jit(jax.vmap(lambda k, f=f: f(k)))(keys) for n, f in starts.items()}
        out["both"] = jax.jit(jax.vmap(lambda k: _uses_both(k)))(keys)
        with unrolled_threefry():
            out["threefry"] = jax.jit(lambda k: jax.random.bits(k, (7, 3)))(keys[0])
        return out

    on = run()
    monkeypatch.setenv(xla_cpu.ENV_OFF, "1")
    assert not xla_cpu.enabled()
    off = run()
    for name in on:
        np.testing.assert_array_equal(on[name], off[name], err_msg=name)
    assert off["both"].shape == (8, 3, 5) and float(jnp.std(off["both"])) > 0.5


def _lowered(shape=(6, 4)):
    # a new function each time: jax caches a jitted function's lowering
    return jax.jit(lambda k: jax.random.uniform(k, shape)).lower(jax.random.PRNGKey(0))


def test_unrolled_threefry_takes_effect_on_this_jax():
    assert "stablehlo.while" in _lowered().as_text()  # jax's rolled CPU loop
    with unrolled_threefry():
        inside = _lowered()
        with unrolled_threefry():  # nested: still unrolled, and the outer block is kept
            assert "stablehlo.while" not in _lowered().as_text()
        assert "stablehlo.while" not in _lowered().as_text()
    assert "stablehlo.while" not in inside.as_text()
    assert "stablehlo.while" in _lowered().as_text()  # put back on exit
    assert xla_cpu._INSTALLED is True
    # the same hash: the same bits
    key = jax.random.PRNGKey(5)
    np.testing.assert_array_equal(inside.compile()(key), _lowered().compile()(key))


def test_unrolled_threefry_changes_only_its_own_thread():
    entered, lowered = threading.Event(), threading.Event()
    seen = {}

    def other():
        with unrolled_threefry():
            entered.set()
            lowered.wait(60)
            seen["inside"] = _lowered((3,)).as_text()

    thread = threading.Thread(target=other)
    thread.start()
    assert entered.wait(60)
    try:
        seen["beside"] = _lowered((3,)).as_text()  # while the other thread is in its block
    finally:
        lowered.set()
        thread.join(60)
    assert "stablehlo.while" in seen["beside"]
    assert "stablehlo.while" not in seen["inside"]


def test_unrolled_threefry_warns_once_when_it_cannot_install(monkeypatch):
    def missing():
        raise AttributeError("module 'jax._src.prng' has no attribute 'threefry2x32_p'")

    monkeypatch.setattr(xla_cpu, "_INSTALLED", None)
    monkeypatch.setattr(xla_cpu, "_jax_tables", missing)
    with pytest.warns(RuntimeWarning, match="cannot install itself"), unrolled_threefry():
        pass
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with unrolled_threefry():  # once only; and the block still runs
            assert "stablehlo.while" in _lowered().as_text()


def test_the_priors_product_is_stated_at_highest_precision_and_changes_no_cpu_bit():
    """The certificate's claims assume ``u = K s`` in float32: a GPU must not run it at
    TF32, and stating HIGHEST changes nothing on the CPU."""
    from corerl_jax.priors.linear import LinearPrior

    keys = jax.random.split(jax.random.PRNGKey(7), 3)
    prior = LinearPrior(K=jax.random.normal(keys[0], (1, 4)) * 30.0, u_max=jnp.full(1, 1e4))
    obs = jax.random.normal(keys[1], (64, 4))
    cuda = _exported(jax.vmap(prior), "cuda", jax.ShapeDtypeStruct((64, 4), jnp.float32))
    assert "dot_general" in cuda and "precision = [HIGHEST, HIGHEST]" in cuda
    plain = jax.jit(jax.vmap(lambda o: jnp.clip(prior.K @ o, -prior.u_max, prior.u_max)))
    np.testing.assert_array_equal(jax.jit(jax.vmap(prior))(obs), plain(obs))
