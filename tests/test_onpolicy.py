"""PPO and TRPO: GAE, losses, the raw-sample ratio, CG, the KL-bounded step, the sweep."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.learners import hparams, onpolicy, ppo, trpo
from corerl_jax.priors.cartpole import cartpole_prior
from corerl_jax.priors.linear import LinearPrior
from tests.caches import counted_compiles
from tests.resume import resumed_after_first_chunk

COMMON = {"lam": 4.0, "adaptive": 0.0, "lam_max": 10.0, "lam_c": 0.2, "lam_warmup": 10.0,
          "warmup_episodes": 0.0}
PPO_HP = {**COMMON, "lr": 1e-3, "gamma": 0.98, "gae_lambda": 0.95, "clip_eps": 0.1,
          "vf_coef": 1.0, "ent_coef": 0.0, "init_log_std": 0.0, "max_grad_norm": 0.0}
TRPO_HP = {**COMMON, "gamma": 0.995, "gae_lambda": 0.98, "max_kl": 0.01, "cg_damping": 0.1,
           "backtrack_coef": 0.5, "vf_lr": 1e-3, "init_log_std": 0.0}


# --- pure pieces --------------------------------------------------------------------------
def test_gae_by_hand_with_a_truncation_in_the_middle():
    # steps 0-1: an episode cut by the time limit at step 1 (bootstraps from V = 7 of the
    # state it reached); steps 2-3: a new episode that terminates at step 3 (no bootstrap)
    rewards = jnp.array([1.0, 2.0, 3.0, 4.0])
    values = jnp.array([0.5, 1.0, 1.5, 2.0])
    next_values = jnp.array([1.0, 7.0, 2.0, 9.0])
    terminated = jnp.array([0.0, 0.0, 0.0, 1.0])
    end = jnp.array([0.0, 1.0, 0.0, 1.0])
    adv, ret = onpolicy.gae(rewards, values, next_values, terminated, end, 0.9, 0.5)
    # deltas: 1 + .9*1 - .5 = 1.4; 2 + .9*7 - 1 = 7.3; 3 + .9*2 - 1.5 = 3.3; 4 - 2 = 2
    # A3 = 2; A2 = 3.3 + .45*2 = 4.2; A1 = 7.3 (episode end); A0 = 1.4 + .45*7.3 = 4.685
    np.testing.assert_allclose(adv, [4.685, 7.3, 4.2, 2.0], rtol=1e-6)
    np.testing.assert_allclose(ret, [5.185, 8.3, 5.7, 4.0], rtol=1e-6)


def test_gaussian_log_prob_kl_and_entropy_against_closed_forms():
    from jax.scipy.stats import norm

    x, mean, log_std = jnp.array([0.3, -1.2]), jnp.array([0.1, 0.4]), jnp.array([0.2, -0.5])
    expected = norm.logpdf(x, mean, jnp.exp(log_std)).sum()
    np.testing.assert_allclose(onpolicy.gaussian_log_prob(x, mean, log_std), expected, rtol=1e-6)
    # KL(N(0, 1) || N(1, 2^2)) = log 2 + (1 + 1) / 8 - 1/2
    kl = onpolicy.gaussian_kl(jnp.zeros(1), jnp.zeros(1), jnp.ones(1), jnp.log(2.0) * jnp.ones(1))
    np.testing.assert_allclose(kl, math.log(2) + 0.25 - 0.5, rtol=1e-6)
    np.testing.assert_allclose(onpolicy.gaussian_entropy(jnp.zeros(1)),
                               0.5 * math.log(2 * math.pi * math.e), rtol=1e-6)


def test_running_moments_equal_numpy_over_the_union_of_batches():
    rng = np.random.default_rng(0)
    a, b = rng.normal(3.0, 2.0, (50, 3)), rng.normal(-1.0, 0.5, (30, 3))
    wa = np.ones(50)
    wb = np.r_[np.ones(20), np.zeros(10)]  # the last 10 rows are padding
    m = onpolicy.moments_init((3,))
    m = onpolicy.moments_update(m, jnp.asarray(a, jnp.float32), jnp.asarray(wa))
    m = onpolicy.moments_update(m, jnp.asarray(b, jnp.float32), jnp.asarray(wb))
    union = np.concatenate([a, b[:20]])
    np.testing.assert_allclose(m.mean, union.mean(0), rtol=1e-5)
    np.testing.assert_allclose(m.var, union.var(0), rtol=1e-4)
    assert float(m.count) == 70


def test_ppo_loss_and_ratio_by_hand():
    total, parts = ppo.ppo_loss(
        log_prob_new=jnp.array([0.0, -1.0]), log_prob_old=jnp.array([-0.5, -0.5]),
        adv=jnp.array([1.0, -2.0]), value_new=jnp.array([1.0, 3.0]),
        value_old=jnp.array([0.0, 3.5]), returns=jnp.array([2.0, 2.0]),
        weight=jnp.ones(2), log_std=jnp.zeros(1), clip_eps=0.2, vf_coef=0.5, ent_coef=0.01,
        clip_value=True)
    # ratios e^.5 = 1.6487 and e^-.5 = .6065; clipped 1.2 and .8:
    # min(1.6487, 1.2) = 1.2; min(-1.2131, -1.6) = -1.6 -> policy loss -(1.2 - 1.6)/2 = .2
    np.testing.assert_allclose(parts["policy_loss"], 0.2, rtol=1e-5)
    # values clipped to [0.2, 3.3]: max((1-2)^2, (.2-2)^2) = 3.24, max(1, 1.69) = 1.69
    np.testing.assert_allclose(parts["value_loss"], 0.5 * (3.24 + 1.69) / 2, rtol=1e-5)
    entropy = 0.5 * math.log(2 * math.pi * math.e)
    np.testing.assert_allclose(total, 0.2 + 0.5 * 1.2325 - 0.01 * entropy, rtol=1e-5)
    np.testing.assert_allclose(parts["clip_frac"], 1.0)


def test_conjugate_gradient_solves_an_spd_system():
    rng = np.random.default_rng(1)
    m = rng.normal(size=(6, 6))
    a = m @ m.T + 6 * np.eye(6)
    b = rng.normal(size=6)
    matvec = lambda v: jnp.asarray(a, jnp.float32) @ v  # noqa: E731
    x = trpo.conjugate_gradient(matvec, jnp.asarray(b, jnp.float32), iters=12)
    np.testing.assert_allclose(x, np.linalg.solve(a, b), rtol=1e-3, atol=1e-5)
    # the curvature x^T A x from the loop's extra pass, at the same x
    x2, xax = trpo.conjugate_gradient(matvec, jnp.asarray(b, jnp.float32), iters=12,
                                      curvature=True)
    np.testing.assert_array_equal(x2, x)
    np.testing.assert_allclose(xax, np.asarray(x, np.float64) @ a @ np.asarray(x, np.float64),
                               rtol=1e-5)


def test_line_search_backtracks_until_the_surrogate_improves_within_the_kl_bound():
    surrogate = lambda th: -((th[0] - 1.0) ** 2)  # noqa: E731  maximum at 1
    kl = lambda th: th[0] ** 2  # noqa: E731
    th0, step = jnp.zeros(1), jnp.array([4.0])
    # steps 4 (worse) and 2 (no gain) are refused; 1 is the first that improves
    th, frac, gain, kl_new = trpo.line_search(surrogate, kl, th0, step, 10.0, 0.5, 5)
    np.testing.assert_allclose([th[0], frac, gain, kl_new], [1.0, 0.25, 1.0, 1.0])
    # with max_kl .5 the step to 1 (KL 1) is refused too: .5 is taken
    th, frac, gain, kl_new = trpo.line_search(surrogate, kl, th0, step, 0.5, 0.5, 5)
    np.testing.assert_allclose([th[0], frac, gain, kl_new], [0.5, 0.125, 0.75, 0.25])
    # nothing improves: the parameters stay
    th, frac, gain, kl_new = trpo.line_search(lambda t: -(t[0] ** 2), kl, th0, step, 10.0,
                                              0.5, 5)
    np.testing.assert_allclose([th[0], frac, gain, kl_new], [0.0, 0.0, 0.0, 0.0])


# --- on a real rollout ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def cartpole():
    return envs_jax.make("cartpole"), cartpole_prior("hinf")


def _rollout(agent, hp, prior, key=0):
    ts = agent.init(jax.random.PRNGKey(key), hp)
    env, N, T = agent.env, agent.config.n_envs, agent.env.episode_steps
    x0s = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(9), N))
    keys = jax.random.split(jax.random.PRNGKey(10), T * N).reshape(T, N, -1)
    f = jax.jit(lambda ts, hp, prior: agent.rollout(ts, hp, prior, x0s, keys,
                                                    jnp.arange(N)))
    return ts, f(ts, hp, prior)


def test_ratio_is_taken_on_the_raw_policy_sample_not_the_executed_action(cartpole):
    env, prior = cartpole
    agent = ppo.PPO(env, ppo.PPOConfig.create(hidden=(8, 8), value_hidden=(8, 8), n_envs=2))
    hp = hparams(agent.config, **PPO_HP)
    # a prior that saturates the force at every step, and one that does nothing
    harsh = LinearPrior(K=jnp.full((1, 4), 500.0), u_max=jnp.full((1,), 1e3))
    ts, (batch, _) = _rollout(agent, hp, prior)
    _, (batch_harsh, _) = _rollout(agent, hp, harsh)
    # the same first observation and noise give the same raw sample and log-probability
    # whatever the prior and the clipping make of the executed action
    np.testing.assert_array_equal(batch.u_rl[0], batch_harsh.u_rl[0])
    np.testing.assert_array_equal(batch.log_prob[0], batch_harsh.log_prob[0])
    for b in (batch, batch_harsh):
        np.testing.assert_allclose(b.log_prob, onpolicy.gaussian_log_prob(b.u_rl, b.mean,
                                                                          ts.log_std), rtol=1e-5)
    # the harsh prior saturates: the executed action is +-10 N, u_rl is not
    assert float(jnp.max(jnp.abs(batch_harsh.u_rl))) < 9.0
    # at the behaviour parameters the ratio is exactly 1 on every sample
    data = agent.flat_samples(batch_harsh, jnp.ones_like(batch_harsh.reward),
                              jnp.zeros_like(batch_harsh.reward))
    _, parts = agent.minibatch_loss((ts.policy, ts.log_std, ts.value), ts, hp, data)
    np.testing.assert_allclose(parts["approx_kl"], 0.0, atol=1e-7)
    np.testing.assert_allclose(parts["policy_loss"], -1.0, rtol=1e-6)


def test_ppo_gradient_clipping_is_compiled_in_where_any_run_of_the_grid_clips(cartpole):
    env, prior = cartpole
    small = {"hidden": (8, 8), "value_hidden": (8, 8), "n_envs": 2, "minibatch_size": 50,
             "epochs": 1}
    cfg = config_lib.load("tests/configs/tiny_ppo.yaml")
    cfg = dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, **small))
    assert not sweep_lib.make_agent(config_lib.validate(cfg), env).clips_gradients
    # an axis with one clipping value builds the learner with clipping, whatever the base
    axis = dataclasses.replace(cfg, sweep=dataclasses.replace(
        cfg.sweep, axes={"ppo.max_grad_norm": [0.0, 1e-3]}))
    agent = sweep_lib.make_agent(config_lib.validate(axis), env)
    assert agent.clips_gradients and agent.config.max_grad_norm == pytest.approx(1e-3)

    def hp_at(agent, max_grad_norm):
        return hparams(agent.config, **{**PPO_HP, "max_grad_norm": max_grad_norm})

    def updated(agent, hp):
        """The policy after one update of a rollout."""
        ts, (batch, _) = _rollout(agent, hp, prior, key=2)
        adv, returns, _ = agent.advantages(ts, hp, batch)
        ts, _ = jax.jit(agent.update)(ts, hp, batch, adv, returns, jax.random.PRNGKey(3))
        return ts.policy

    plain = ppo.PPO(env, ppo.PPOConfig.create(**small))
    unclipped = updated(plain, hp_at(plain, 0.0))
    # a run at 0 in the clipping program takes the same step as in the program without it
    same = jax.tree.map(np.allclose, updated(agent, hp_at(agent, 0.0)), unclipped)
    assert all(jax.tree.leaves(same))
    # at 1e-3 the clip acts. Adam ignores a constant scale of the gradients, but the
    # clip's scale (1e-3 over each step's norm) changes from step to step, so the four
    # minibatch steps end elsewhere; compiled out, they would end where unclipped ones do
    clipped = updated(agent, hp_at(agent, 1e-3))
    gap = max(float(jnp.max(jnp.abs(a - b)))
              for a, b in zip(jax.tree.leaves(clipped), jax.tree.leaves(unclipped), strict=True))
    assert gap > 1e-4
    # a learner without clipping refuses hparams that ask for it, and if given them
    # anyway (its hp built elsewhere), its step is NaN, not silently unclipped
    with pytest.raises(ValueError, match="max_grad_norm"):
        hparams(plain.config, max_grad_norm=0.5)
    policy = updated(plain, hp_at(plain, 0.0).replace(max_grad_norm=np.float32(0.5)))
    assert all(bool(jnp.all(jnp.isnan(x))) for x in jax.tree.leaves(policy))


def test_trpo_step_respects_the_kl_bound_and_improves_the_surrogate(cartpole):
    env, prior = cartpole
    agent = trpo.TRPO(env, trpo.TRPOConfig.create(hidden=(8, 8), value_hidden=(8, 8), n_envs=2,
                                                  cg_iters=8, backtrack_iters=10))
    hp = hparams(agent.config, **TRPO_HP)
    ts, (batch, _) = _rollout(agent, hp, prior, key=1)
    adv, returns, _ = agent.advantages(ts, hp, batch)
    data = agent.flat_samples(batch, adv, returns)
    data["adv"] = agent.normalize_advantages(data["adv"], data["weight"])
    for max_kl in (1e-3, 1e-2):
        hp_k = hp.replace(max_kl=jnp.float32(max_kl))
        _, _, info = jax.jit(agent.policy_step)(ts, hp_k, data)
        assert float(info["step_frac"]) > 0  # a step was taken
        assert 0 < float(info["approx_kl"]) <= max_kl * (1 + 1e-4)
        assert float(info["surrogate_gain"]) > 0


@pytest.fixture(scope="module")
def tiny_sweep():
    """``tiny_sweep(algo)``: tests/configs/tiny_{algo}.yaml swept once per module, as
    (its config, env, prior, the backend compiles of the sweep, the sweep's output)."""
    done = {}

    def get(algo):
        if algo not in done:
            cfg = config_lib.load(f"tests/configs/tiny_{algo}.yaml")
            # warm-up: the plan's shape probe and the prior synthesis (host-side) compile
            # op by op, once per process
            env = sweep_lib.make_env(cfg)
            sweep_lib.make_plan(cfg, sweep_lib.make_agent(cfg, env))
            prior = sweep_lib.make_prior(cfg, env)
            with counted_compiles() as count:  # no program another test or worker stored
                out = sweep_lib.run(cfg, progress=False, log=lambda *_: None,
                                    compile_cache=False)
            done[algo] = cfg, env, prior, count, out
        return done[algo]

    return get


@pytest.mark.parametrize("algo", ["ppo", "trpo"])
def test_sweep_compiles_once_and_a_grid_element_equals_a_single_run(algo, tiny_sweep):
    cfg, env, prior, count, out = tiny_sweep(algo)
    assert len(count) == 2, count  # init and the chunk program, reused by both chunks
    V, S, E = len(out.variants), cfg.sweep.seeds, cfg.sweep.episodes
    assert out.metrics["improvement"].shape == (V, S, E)
    assert np.all(np.isfinite(out.metrics["episode_return"]))
    # eval only on episodes e with (e + 1) % eval_every == 0
    ev = np.isfinite(out.metrics["eval_return"][0, 0])
    np.testing.assert_array_equal(ev, (np.arange(E) + 1) % cfg.sweep.eval_every == 0)
    # paired design: seed s has the same initial states in every variant
    np.testing.assert_allclose(out.metrics["prior_return"][0], out.metrics["prior_return"][1])
    np.testing.assert_allclose(out.metrics["lam_mean"][1], 4.0, rtol=1e-6)
    # grid element (lam=4, seed 1) == a single un-vmapped run, trained in one chunk
    agent = sweep_lib.make_agent(cfg, env)
    hp = jax.tree.map(lambda x: x[1 * S + 1], grid_lib.hparams(cfg, out.variants))
    _, m = jax.jit(agent.train, static_argnums=3)(grid_lib.run_key(cfg.sweep.seed, 1), hp,
                                                   prior, E)
    for name in ("episode_return", "prior_return", "value_loss", "max_abs_theta"):
        np.testing.assert_allclose(out.metrics[name][1, 1], m[name], rtol=2e-3, atol=1e-3,
                                   err_msg=name)


def test_episodes_must_be_whole_iterations():
    cfg = config_lib.load("tests/configs/tiny_ppo.yaml")
    data = config_lib.to_dict(cfg)
    data["sweep"]["episodes"] = 6  # n_envs is 4
    with pytest.raises(config_lib.ConfigError, match=r"sweep.episodes: expected a multiple of"
                                                     r" ppo.n_envs \(4\)"):
        config_lib.from_dict(data)
    data["sweep"]["episodes"] = 8
    data["trpo"]["backtrack_coef"] = 1.5
    with pytest.raises(config_lib.ConfigError, match=r"trpo\.backtrack_coef"):
        config_lib.from_dict(data)
    assert dataclasses.replace(cfg).algo == "ppo"


def test_adaptive_lambda_is_warmup_then_td_rule_in_reward_units(cartpole):
    env, prior = cartpole
    agent = ppo.PPO(env, ppo.PPOConfig.create(hidden=(8, 8), value_hidden=(8, 8), n_envs=2))
    warm = hparams(agent.config, **{**PPO_HP, "adaptive": 1.0, "warmup_episodes": 5.0})
    _, (_, acc) = _rollout(agent, warm, prior)
    np.testing.assert_allclose(acc["lam"] / acc["n"], 10.0, rtol=1e-6)  # episodes 0, 1 < 5
    live = hparams(agent.config, **{**PPO_HP, "adaptive": 1.0, "lam_max": 7.0})
    _, (batch, acc) = _rollout(agent, live, prior)
    lam_mean = np.asarray(acc["lam"] / acc["n"])
    # step 0 uses the warm-up constant (10); the other 99 steps lie in [0, lam_max)
    assert np.all(lam_mean <= (10.0 + 99 * 7.0) / 100) and np.all(lam_mean > 0)
    # the rule at step 1 by hand: delta = r_0 + gamma V(s_1) - V(s_0) (reward scale 1 here)
    delta = batch.reward[0] + 0.98 * batch.value[1] - batch.value[0]
    lam1 = 7.0 * (1.0 - np.exp(-0.2 * np.abs(delta)))
    # executed action at step 1 from u_rl, the prior and lam1 reproduces the next state
    u_exec = np.clip((batch.u_rl[1] + lam1[:, None] * jax.vmap(prior)(batch.obs[1]))
                     / (1.0 + lam1[:, None]), -10.0, 10.0)
    x_next = jax.vmap(env.next_state)(batch.obs[1], jnp.asarray(u_exec))
    np.testing.assert_allclose(x_next, batch.obs[2], rtol=1e-4, atol=1e-5)


def test_ppo_sweep_interrupted_then_resumed_equals_uninterrupted(tmp_path, tiny_sweep):
    cfg, *_, whole = tiny_sweep("ppo")
    resumed = resumed_after_first_chunk(cfg, tmp_path)
    for name in ("episode_return", "value_loss", "policy_std", "eval_return"):
        np.testing.assert_array_equal(resumed.metrics[name], whole.metrics[name], err_msg=name)


def test_an_iteration_traces_the_env_step_twice_and_its_prior_kind_is_the_prior_alone(
        cartpole, monkeypatch):
    """Training has its own rollout; the prior alone and the evaluation share one traced
    rollout (two env steps in the program, not three); the PRIOR kind is the standalone
    prior rollout of each env, bit for bit."""
    from corerl_jax.learners.rollout import PRIOR, prior_rollout

    env, prior = cartpole
    agent = ppo.PPO(env, ppo.PPOConfig.create(hidden=(8, 8), value_hidden=(8, 8), n_envs=2),
                    eval_every=1)
    hp = hparams(agent.config, **PPO_HP)
    ts = agent.init(jax.random.PRNGKey(0), hp)
    calls, step = [], type(env).step
    monkeypatch.setattr(type(env), "step",
                        lambda self, *a, **k: (calls.append(1), step(self, *a, **k))[1])
    jax.make_jaxpr(agent.run_iteration)(ts, hp, prior, jnp.arange(2))
    assert len(calls) == 2
    monkeypatch.undo()

    N, T = agent.config.n_envs, env.episode_steps
    x0s = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(9), N))
    keys = jax.random.split(jax.random.PRNGKey(10), T * N).reshape(T, N, -1)
    _, acc = jax.jit(lambda ts: agent.rollout(ts, hp, prior, x0s, keys, jnp.arange(N),
                                              jnp.int32(PRIOR)))(ts)
    ret, stats = jax.jit(jax.vmap(lambda x: prior_rollout(env, prior, x, agent.low,
                                                          agent.high)))(x0s)
    np.testing.assert_array_equal(acc["ret"], ret)
    for name in stats:
        np.testing.assert_array_equal(acc["stats"][name], stats[name])
