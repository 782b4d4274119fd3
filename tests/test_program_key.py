"""The sweep's program key holds what makes the program, and nothing that is its data.

The λ values, every traced hyperparameter, the base seed, the episode count, the
checkpoint settings and the trackers are the chunk program's arguments or no part of it:
a config that changes only them must load the program (docs/sweep.md). Both configs are
traced here, so a learner that bakes a traced value into its program fails the test.
The accelerator's model and the CPU workarounds' switch make another program."""

import jax
import numpy as np
import pytest
import yaml

from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax.fields import traced_names
from corerl_jax.mixing import SET_BY_VARIANT
from corerl_jax.runtime import program_cache
from corerl_jax.sweep.build import make_agent, make_env, make_prior
from corerl_jax.sweep.plan import make_plan
from corerl_jax.sweep.program import compile_sweep, program_context, to_devices
from envs_jax import xla_cpu


@pytest.fixture(autouse=True)
def _own_secret(tmp_path_factory, monkeypatch):
    """Each test its own installation secret (never the user's config folder)."""
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("config")))


def _tiny(algo: str) -> dict:
    name = "tiny" if algo == "ddpg" else f"tiny_{algo}"
    with open(f"tests/configs/{name}.yaml") as f:
        data = yaml.safe_load(f)
    n = 1 if algo == "ddpg" else data[algo]["n_envs"]  # on-policy: whole iterations
    data["sweep"].update(seeds=1, episodes=2 * n, chunk_episodes=n)
    return data


def _changed(value):
    """Another value of a traced field, within every field's range."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return value + 3
    return value * 0.9 if value else 0.01


def _data_only_change(data: dict, algo: str) -> dict:
    """``data`` with new λ values (as many), every traced hyperparameter of the learner
    and the mixing section changed (a field compiled out at 0 stays 0), and the seed,
    episodes, checkpoint settings and trackers changed."""
    cfg = config_lib.from_dict(data)
    learner, zero = getattr(cfg, algo), getattr(type(getattr(cfg, algo)), "ZERO_COMPILES_OUT", ())
    out = {**data, "sweep": {**data["sweep"], "lams": [0.0, 8.0], "seed": 7,
                             "episodes": 2 * data["sweep"]["episodes"],
                             "checkpoint_every": 5, "checkpoint_minutes": 1.0,
                             "keep_checkpoints": 4, "log": ["tensorboard"]}}
    out[algo] = {**data[algo], **{n: _changed(getattr(learner, n))
                                  for n in traced_names(type(learner))
                                  if n != "mixing" and not (n in zero and not getattr(learner, n))}}
    out["mixing"] = {**data["mixing"], **{n: _changed(getattr(cfg.mixing, n))
                                          for n in type(cfg.mixing).traced_names()
                                          if n not in SET_BY_VARIANT}}
    return out


def _program(data: dict):
    """``(key, StableHLO text)`` of the sweep's chunk program for the config ``data``."""
    cfg = config_lib.validate(config_lib.from_dict(data))
    env = make_env(cfg)
    agent = make_agent(cfg, env)
    plan = make_plan(cfg, agent)
    prog = compile_sweep(agent, plan.n_devices)
    shard = lambda x: to_devices(x, prog.sharding)  # noqa: E731
    hp = shard(grid_lib.pad(grid_lib.hparams(cfg, plan.variants), plan.n_padded))
    seeds = shard(grid_lib.pad(grid_lib.seed_indices(cfg, len(plan.variants)), plan.n_padded))
    rep = lambda x: to_devices(x, prog.replicated)  # noqa: E731
    with xla_cpu.unrolled_threefry():
        state = prog.init.lower(rep(np.uint32(cfg.sweep.seed)), seeds, hp).out_info
        chunk = min(cfg.sweep.chunk_episodes, cfg.sweep.episodes)
        args = (state, hp, rep(make_prior(cfg, env)), rep(np.arange(chunk, dtype=np.int32)),
                rep(np.int32(cfg.sweep.episodes)), rep(prog.env_data))
        text = prog.chunk.lower(*args).as_text()
    key = program_cache.program_key("chunk", args, context=program_context(cfg, agent))
    return key, text


@pytest.mark.parametrize("algo", ["ddpg", pytest.param("ppo", marks=pytest.mark.slow),
                                  pytest.param("trpo", marks=pytest.mark.slow)])
def test_what_is_data_in_the_program_is_not_in_its_key(algo):
    data = _tiny(algo)
    key, text = _program(data)
    other_key, other_text = _program(_data_only_change(data, algo))
    assert other_text == text  # the same program: the values are its arguments
    assert other_key == key
    # another number of λs is another shape: another program
    fewer = {**data, "sweep": {**data["sweep"], "lams": [4.0]}}
    assert _program(fewer)[0] != key


def test_a_static_field_or_a_traced_zero_that_compiles_out_is_in_the_key():
    """The learner's sizes shape the program; PPO's ``max_grad_norm`` 0 compiles the
    clipping out, so its being 0 is in the key (its value is not)."""
    def key(data):
        cfg = config_lib.from_dict(data)
        agent = make_agent(cfg, make_env(cfg))
        return program_cache.fingerprint(program_context(cfg, agent)).hexdigest()

    ddpg = _tiny("ddpg")
    assert key(ddpg) != key({**ddpg, "ddpg": {**ddpg["ddpg"], "batch_size": 8}})
    assert key(ddpg) == key({**ddpg, "ppo": {"lr": 0.5}})  # another learner's section
    ppo = _tiny("ppo")
    clip = {**ppo, "ppo": {**ppo["ppo"], "max_grad_norm": 0.5}}
    assert key(ppo) != key(clip)
    assert key(clip) == key({**ppo, "ppo": {**ppo["ppo"], "max_grad_norm": 2.0}})


class _FakeDevice:
    """A device as jax describes one: another model of the same platform."""

    def __init__(self, real, kind, capability=None):
        self.real, self.device_kind, self.platform = real, kind, real.platform
        if capability is not None:
            self.compute_capability = capability

    def __str__(self):
        return str(self.real)


def test_the_accelerators_model_and_the_cpu_workarounds_are_in_the_key(monkeypatch):
    args, ctx = (np.zeros(3, np.float32),), {"v": 1}
    key = program_cache.program_key("chunk", args, context=ctx)
    real = jax.devices()
    for kind, capability in (("NVIDIA H100 80GB HBM3", "9.0"), ("NVIDIA H200", "9.0"),
                             ("NVIDIA H100 80GB HBM3", "8.0")):
        monkeypatch.setattr(jax, "devices", lambda *a, k=kind, c=capability: [
            _FakeDevice(d, k, c) for d in real])
        other = program_cache.program_key("chunk", args, context=ctx)
        assert other != key, (kind, capability)
        key = other
    monkeypatch.setattr(jax, "devices", lambda *a: real)
    plain = program_cache.program_key("chunk", args, context=ctx)
    monkeypatch.setenv(xla_cpu.ENV_OFF, "1")
    assert program_cache.program_key("chunk", args, context=ctx) != plain
    monkeypatch.delenv(xla_cpu.ENV_OFF)
    assert program_cache.program_key("chunk", args, context=ctx) == plain

