"""The program cache's key: it must change with anything tracing reads, refuse what it
cannot describe, and a loaded program must compute what the traced one does."""

import dataclasses
import functools
import hashlib
import importlib
import os
import pickle
import stat
import sys
import threading

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax.runtime import program_cache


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


class _UserThing:  # a class from outside the project's packages: keyed by its code
    def __init__(self):
        self.gain = 1.0

    def act(self, x):
        return self.gain * x


@pytest.fixture(autouse=True)
def _own_secret(tmp_path_factory, monkeypatch):
    """Each test its own installation secret (never the user's config folder)."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("config")))


def test_user_code_counts_by_its_code_and_what_cannot_be_read_is_not_cached():
    thing = _UserThing()
    assert _digest({"env": thing}) == _digest({"env": _UserThing()})
    thing.gain = 2.0
    assert _digest({"env": thing}) != _digest({"env": _UserThing()})
    scale = 3.0
    assert _digest((1, lambda x: x)) == _digest((1, lambda x: x))
    assert _digest(lambda x: x * scale) != _digest(lambda x: x + scale)  # the code
    assert _digest(lambda x: x * scale) == _digest(lambda x: x * scale)
    # library code is versioned, so it is fine to name
    program_cache.fingerprint((jnp.tanh, np.float32, jax.nn.relu, functools.partial(max, 1)))
    with pytest.raises(program_cache.UncacheableError, match="cannot fingerprint"):
        program_cache.fingerprint({"env": threading.Lock()})  # no content to read


PRIOR_SOURCE = """
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Prior:
    k: jnp.ndarray

    def __call__(self, obs):
        return {body}


def make_prior(env, options):
    return Prior(k=jnp.full((1, env.obs_size), -0.5, jnp.float32))
"""


def _user_module(tmp_path, monkeypatch, body: str):
    """The user's module ``tmp_prior_mod`` with ``Prior.__call__`` returning ``body``,
    imported afresh (as a new process would)."""
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    (tmp_path / "tmp_prior_mod.py").write_text(PRIOR_SOURCE.format(body=body))
    sys.modules.pop("tmp_prior_mod", None)
    importlib.invalidate_caches()
    monkeypatch.delitem(sys.modules, "tmp_prior_mod", raising=False)
    return importlib.import_module("tmp_prior_mod")


def test_a_users_pytree_argument_keys_the_program_by_its_code(tmp_path, monkeypatch):
    """The prior is an argument of the chunk program: its class's code is in the key."""
    devices = [jax.devices()[0]]
    obs = jnp.arange(4.0)

    def build(mod):
        prior = mod.make_prior(envs_jax.make("cartpole"), {})
        prog = program_cache.compile_program(jax.jit(lambda p, o: p(o)), (prior, obs),
                                             name="act", context={}, folder=tmp_path / "c",
                                             devices=devices)
        return prog, np.asarray(prog(prior, obs))

    mod = _user_module(tmp_path, monkeypatch, "self.k @ obs")
    (first, a), (again, b) = build(mod), build(mod)
    assert (first.loaded, again.loaded) == (False, True)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, [-3.0])
    edited = _user_module(tmp_path, monkeypatch, "2.0 * (self.k @ obs)")
    new, c = build(edited)
    assert not new.loaded and new.key != first.key
    np.testing.assert_array_equal(c, [-6.0])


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


def test_only_entries_this_installation_wrote_are_unpickled(tmp_path, monkeypatch):
    devices = [jax.devices()[0]]
    step = jax.jit(lambda x: x * 2.0 + 1.0)
    x = jnp.arange(3.0)

    def build():
        return program_cache.compile_program(step, (x,), name="step", context={},
                                             folder=tmp_path / "c", devices=devices)

    assert not build().loaded
    key_file = program_cache.key_file()
    assert stat.S_IMODE(key_file.stat().st_mode) == 0o600
    assert build().loaded
    # another installation (another secret) wrote the entries: never unpickled
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "other"))
    unpickled = []
    real_loads = pickle.loads
    monkeypatch.setattr(pickle, "loads", lambda b: unpickled.append(1) or real_loads(b))
    prog = build()
    assert not prog.loaded and unpickled == []
    np.testing.assert_array_equal(prog(x), step(x))
    assert build().loaded  # rewritten under this installation's tag
    # a key file others can read: nothing cached, and one line says why
    program_cache.key_file().chmod(0o644)
    lines = []
    plain = program_cache.compile_program(step, (x,), name="step", context={},
                                          folder=tmp_path / "c", devices=devices,
                                          log=lines.append)
    assert not plain.loaded and plain.key is None
    assert len(lines) == 1 and "readable by others" in lines[0]


@pytest.mark.slow  # three sweeps, about 40 s on 2 busy cores
def test_a_sweep_with_a_users_prior_replays_no_stale_program(tmp_path, monkeypatch):
    """``prior.kind: module:make_prior`` on a built-in env, through the whole sweep: an
    unchanged rerun loads the program and repeats the results; an edited ``__call__``
    compiles a new program, with the new prior's results."""
    from corerl_jax import config as config_lib
    from corerl_jax import sweep

    cfg = config_lib.from_dict({
        "algo": "ddpg", "env": {"name": "cartpole"}, "prior": {"kind": "tmp_prior_mod:make_prior"},
        "sweep": {"seeds": 1, "lams": [1.0], "adaptive": False, "episodes": 1,
                  "chunk_episodes": 1, "eval_every": 0},
        "mixing": {"warmup_episodes": 1},
        "ddpg": {"hidden": [4, 4], "buffer_size": 64, "batch_size": 8}})

    def run(body):
        _user_module(tmp_path, monkeypatch, body)
        out = sweep.run(cfg, progress=False, log=lambda *_: None)
        return out.programs, out.metrics["prior_return"], out.metrics["episode_return"]

    first, again = run("self.k @ obs"), run("self.k @ obs")
    assert (first[0], again[0]) == ("traced", "loaded")
    for a, b in zip(first[1:], again[1:], strict=True):
        np.testing.assert_array_equal(a, b)
    edited = run("-(self.k @ obs)")  # pushes the pole the wrong way
    assert edited[0] == "traced"
    assert not np.array_equal(edited[1], first[1])


def test_a_structure_is_hashed_whole_however_its_parts_are_made():
    """Node data is made afresh by each call (a dict's key list): a freed one's id, reused
    by the next, must not pass for an object already hashed (it once did, at random)."""
    from corerl_jax.runtime.fingerprint import fingerprint_types

    def digest(tree):
        h = hashlib.sha256()
        fingerprint_types(jax.tree.structure(tree), h)
        return h.hexdigest()

    one, other = {"a": {"x": 1}, "b": {"y": 1}}, {"a": {"x": 1}, "b": {"z": 1}}
    assert digest(one) == digest({"a": {"x": 2}, "b": {"y": 3}})  # leaves are not structure
    assert digest(one) != digest(other)
