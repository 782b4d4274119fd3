"""The program cache's key: it must change with anything tracing reads, refuse what it
cannot describe, and a loaded program must compute what the traced one does."""

import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax import program_cache


def _digest(obj):
    return program_cache.fingerprint(obj).hexdigest()


def test_fingerprint_follows_the_arrays_an_env_holds():
    env = envs_jax.make("cartpole")
    other = envs_jax.make("cartpole")
    assert _digest(env) == _digest(other)  # the same content, another object
    heavier = envs_jax.make("cartpole", masspole=0.2)
    assert _digest(heavier) != _digest(env)
    # an array held deep inside (the car-following chain's recorded episodes)
    a = envs_jax.make("car_following")
    b = envs_jax.make("car_following")
    assert _digest(a) == _digest(b)
    episodes = np.array(b.params.episodes)
    episodes[0, 0, 0] += 1.0
    b.params = dataclasses.replace(b.params, episodes=jnp.asarray(episodes))
    assert _digest(a) != _digest(b)


class _UserThing:  # a class from outside the project's packages
    def __init__(self):
        self.gain = 1.0


def test_code_from_outside_the_packages_is_not_cached():
    with pytest.raises(program_cache.UncacheableError, match="outside"):
        program_cache.fingerprint({"env": _UserThing()})
    with pytest.raises(program_cache.UncacheableError, match="outside"):
        program_cache.fingerprint((1, lambda x: x))
    # library code is versioned, so it is fine to name
    program_cache.fingerprint((jnp.tanh, np.float32, jax.nn.relu))


def test_key_changes_with_shapes_and_name():
    ctx = {"gain": 2.0}
    k1 = program_cache.program_key("chunk", (jnp.zeros(3),), context=ctx)
    assert k1 == program_cache.program_key("chunk", (jnp.zeros(3),), context=ctx)
    assert k1 != program_cache.program_key("chunk", (jnp.zeros(4),), context=ctx)
    assert k1 != program_cache.program_key("init", (jnp.zeros(3),), context=ctx)
    assert k1 != program_cache.program_key("chunk", (jnp.zeros(3),), context={"gain": 3.0})


def test_a_loaded_program_computes_what_the_traced_one_does(tmp_path):
    devices = [jax.devices()[0]]

    @functools.partial(jax.jit, donate_argnums=0)  # a loaded executable keeps the donation
    def step(state, x):
        return {"w": state["w"] * 0.5 + jnp.sin(x)}, {"loss": jnp.sum(state["w"] ** 2)}

    def args():
        return ({"w": jnp.arange(4.0)}, jnp.ones(4))

    def build():
        return program_cache.compile_program(step, args(), name="step", context={"v": 1},
                                             folder=tmp_path, devices=devices)

    first, second = build(), build()
    assert (first.loaded, second.loaded) == (False, True)
    expect = step(*args())
    for prog in (first, second):
        got = prog(*args())
        assert jax.tree.structure(got) == jax.tree.structure(expect)
        jax.tree.map(np.testing.assert_array_equal, got, expect)
    # a corrupt file is compiled again (and rewritten), never an error
    for path in tmp_path.iterdir():
        path.write_bytes(b"not a program")
    again = build()
    assert not again.loaded
    jax.tree.map(np.testing.assert_array_equal, again(*args()), expect)
    assert build().loaded
    # no folder: plain compile
    plain = program_cache.compile_program(step, args(), name="step", context={}, folder=None,
                                          devices=devices)
    assert not plain.loaded
    jax.tree.map(np.testing.assert_array_equal, plain(*args()), expect)


def test_a_cached_program_is_not_stored_a_second_time_by_xla(tmp_path):
    """The program cache keeps the executable; XLA's persistent cache (on in the tests, every
    program stored) must not get a copy of it, while a plain compile still lands there."""
    xla_dir = jax.config.jax_compilation_cache_dir
    if not xla_dir:
        pytest.skip("no XLA persistent cache in this session")
    devices = [jax.devices()[0]]

    @jax.jit
    def program_cache_only_probe(x):
        return jnp.cos(x) * 3.0 + 0.25

    @jax.jit
    def plain_compile_probe(x):
        return jnp.cos(x) * 3.0 - 0.25

    def stored(name):
        return [p for p in os.listdir(xla_dir) if p.startswith(f"jit_{name}-")]

    x = jnp.arange(5.0)
    prog = program_cache.compile_program(program_cache_only_probe, (x,), name="probe",
                                         context={"v": 2}, folder=tmp_path, devices=devices)
    assert not prog.loaded and len(list(tmp_path.iterdir())) == 1
    assert stored("program_cache_only_probe") == []
    plain_compile_probe.lower(x).compile()
    assert len(stored("plain_compile_probe")) == 1
    np.testing.assert_array_equal(prog(x), program_cache_only_probe(x))
