"""Exported policies: reloaded, they are the sweep's final state and act as its evaluation.

The exported numbers are bit for bit the final checkpoint's. The actions are compared with
the sweep's own outputs: ``probes.npz`` holds the deterministic mixed action at the probe
states after the last episode (fixed λ), and ``results.csv``'s ``eval_return`` of the last
episode is the evaluation rollout's return, which the reloaded policy reproduces from the
same start (every λ, the adaptive one's per-step TD rule included). Those agree to about
1e-6, not bit for bit: XLA:CPU sums a network's dot products in another order
in another program (the sweep's is vmapped over the runs on each device and scanned; one
jitted call per observation is not), which moves the last bits of a few % of the
actions; the same jitted program gives the same bits on every call.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import corerl_jax
from corerl_jax import grid as grid_lib
from corerl_jax.outputs import results as results_lib
from corerl_jax.policies import POLICIES_META
from corerl_jax.runtime import checkpoint

TOL = {"rtol": 1e-5, "atol": 1e-6}  # another XLA program's summation order (module docstring)


def _sweep(tmp_path_factory, config: str):
    out = tmp_path_factory.mktemp("policies") / "out"
    return corerl_jax.run(config, out=out, figures=False, progress=False,
                          print_fn=lambda *a: None)


@pytest.fixture(scope="module")
def cartpole(tmp_path_factory):
    return _sweep(tmp_path_factory, "tests/configs/tiny.yaml")


@pytest.fixture(scope="module")
def racecar(tmp_path_factory):
    return _sweep(tmp_path_factory, "tests/configs/tiny_racecar.yaml")


def _probe_check(res):
    probes = np.load(res.out_dir / "probes.npz")
    u_mix = probes["probe_u_mix"]  # [cells, seeds, episodes, P, A]
    variants = list(probes["variants"])
    checked = 0
    for rec in res.policies:
        if rec["lam_mode"] != "fixed":
            continue  # the probes use the episode's mean λ for an adaptive run
        pol = res.policy(rec["variant"], rec["seed"])
        want = u_mix[variants.index(rec["variant"]), rec["seed"], -1]
        got = np.stack([np.asarray(pol(o)) for o in np.asarray(pol.agent.probe_obs)])
        np.testing.assert_allclose(got, want, **TOL)
        checked += 1
    assert checked >= 2


def _final_eval_start(res, pol):
    """The final episode's start state, from the run's key chain (the sweep's init key,
    one split per episode), checked against the exported final key."""
    cfg = res._export.cfg
    agent = pol.agent
    idx = jnp.int32(pol.seed)
    hp = pol._args[1]
    key = agent.init(grid_lib.run_key(jnp.uint32(cfg.sweep.seed), idx), hp).key
    for _ in range(cfg.sweep.episodes - 1):
        key = jax.random.split(key, 3)[0]
    nxt, k_reset, _ = jax.random.split(key, 3)
    np.testing.assert_array_equal(np.asarray(nxt), np.asarray(pol._args[0].key))
    return agent.env.sample_initial_state(k_reset)


def _eval_return(pol, x0) -> np.float32:
    env = pol.agent.env
    step = jax.jit(env.step)
    es = env.reset_to(x0)
    pol.reset()
    ret, reward, alive = np.float32(0.0), 0.0, True
    for _ in range(env.episode_steps):
        es = step(es, pol(es.obs, reward))
        reward = es.reward
        if alive:
            ret = np.float32(ret + np.float32(reward))
        alive = alive and float(es.done) == 0.0
    return ret


def _eval_check(res):
    table = results_lib.read_csv(res.out_dir / results_lib.RESULTS_FILENAME)
    last = max(table["episode"])
    for rec in res.policies:
        pol = res.policy(rec["variant"], rec["seed"])
        rows = [i for i, (v, s, e) in enumerate(zip(table["variant"], table["seed"],
                                                     table["episode"], strict=True))
                if v == rec["variant"] and int(s) == rec["seed"] and int(e) == last]
        want = np.float32(table["eval_return"][rows[0]])
        assert np.isfinite(want)
        got = _eval_return(pol, _final_eval_start(res, pol))
        np.testing.assert_allclose(got, want, rtol=1e-5, err_msg=str(rec))


def _state_check(res):
    """Every exported state leaf equals the final checkpoint's, bit for bit."""
    folder = checkpoint.root(res.out_dir)
    arrays, _ = checkpoint.load_step(folder, checkpoint.steps(folder)[0])
    for rec in res.policies:
        pol = res.policy(rec["variant"], rec["seed"])
        leaves = jax.tree_util.tree_flatten_with_path(pol._args[0])[0]
        assert len(leaves) >= 6
        for path, leaf in leaves:
            saved = arrays["state/" + checkpoint._name(path)][rec["index"]]
            np.testing.assert_array_equal(np.asarray(leaf), saved)


def test_cartpole_policies_act_as_the_final_probes_and_evaluation(cartpole):
    _state_check(cartpole)
    _probe_check(cartpole)
    _eval_check(cartpole)


def test_racecar_policies_act_as_the_final_probes_and_evaluation(racecar):
    _state_check(racecar)
    _probe_check(racecar)
    _eval_check(racecar)
    meta = json.loads((racecar.out_dir / POLICIES_META).read_text())
    assert meta["prior"]["kind"] == "pid" and meta["env"]["observation_size"] == 39
    assert [e[0] for e in meta["env"]["observation"]][:3] == ["speedX", "angle", "trackPos"]


def test_unknown_variant_or_seed_and_a_missing_export_are_clear(cartpole, tmp_path):
    with pytest.raises(ValueError, match=r"variant 'lam=3'.*lam=0, lam=4, adaptive"):
        cartpole.policy("lam=3", 0)
    with pytest.raises(ValueError, match=r"seed 7 .*its seeds: 0\.\.1"):
        cartpole.policy("lam=4", 7)
    (tmp_path / results_lib.RESULTS_FILENAME).write_text(
        (cartpole.out_dir / results_lib.RESULTS_FILENAME).read_text())
    with pytest.raises(FileNotFoundError, match=r"no exported policies.*--overwrite"):
        corerl_jax.load(tmp_path).policy("lam=4", 0)


@pytest.mark.cli
@pytest.mark.parametrize("config", ["tiny_td3", "tiny_sac", "tiny_ppo", "tiny_trpo"])
def test_every_learner_exports_its_final_deterministic_policy(tmp_path_factory, config):
    res = _sweep(tmp_path_factory, f"tests/configs/{config}.yaml")
    _state_check(res)
    _probe_check(res)
    pol = res.policy("adaptive", 1)
    assert not pol.stateless
    obs = np.asarray(pol.agent.probe_obs)[0]
    pol.reset()
    first = np.asarray(pol(obs))
    assert np.all(np.isfinite(first)) and np.asarray(pol(obs, 1.0)).shape == first.shape
