"""The DDPG loop's options (the original's choices, docs/learners.md) and the λ schedule,
pinned against values computed by hand from the stored transitions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax import config as config_lib
from corerl_jax.learners import hparams, replay
from corerl_jax.learners.ddpg import DDPG, DDPGConfig
from corerl_jax.mixing import LambdaState, adaptive_lambda, episode_lambda, step_lambda
from corerl_jax.priors.cartpole import cartpole_prior

HP = {"lam": 4.0, "adaptive": 1.0, "lam_max": 15.0, "lam_c": 0.3, "lam_warmup": 10.0,
      "warmup_episodes": 1.0, "actor_lr": 1e-3, "critic_lr": 1e-3, "gamma": 0.99, "tau": 0.01,
      "noise_sigma": 0.3, "noise_theta": 0.15, "noise_dt": 0.01}
T = 100  # cartpole episode length
N_EP = 3


@pytest.fixture(scope="module")
def env_prior():
    return envs_jax.make("cartpole"), cartpole_prior("hinf")


def _agent(env, lam_schedule="per_step", **static):
    """A small DDPG without evaluation; ``static`` its struct's static fields."""
    config = DDPGConfig.create(**{"hidden": (8, 8), **static},
                               mixing={"lam_schedule": lam_schedule})
    return DDPG(env, config, eval_every=0)


def _frozen(env, **static):
    """A DDPG whose batch exceeds everything it will store: networks never change."""
    return _agent(env, buffer_size=512, batch_size=400, **static)


def _run(agent, prior, n_ep=N_EP, **hp):
    h = hparams(agent.config, **{**HP, **hp})
    ts, m = jax.jit(agent.train, static_argnums=3)(jax.random.PRNGKey(5), h, prior, n_ep)
    data = jax.tree.map(lambda x: np.asarray(x[: int(ts.buffer.size)]), ts.buffer.data)
    return h, ts, m, data


def _rule_from_transitions(agent, ts, h, data):
    """lam_t of step t >= 1 by hand: the rule on the TD error of the PREVIOUS transition,
    from the TARGET networks: r_{t-1} + gamma Q'(s_t, mu'(s_t)) - Q'(s_{t-1}, mu'(s_{t-1}))."""
    v_prev = agent.target_value(ts, jnp.asarray(data.obs))
    v_next = agent.target_value(ts, jnp.asarray(data.next_obs))
    td = data.reward + float(h.gamma) * np.asarray(v_next) - np.asarray(v_prev)
    m = h.mixing
    return np.asarray(adaptive_lambda(td, m.lam_max, m.lam_c)).reshape(-1, T)  # [E, T]


@pytest.fixture(scope="module")
def default_run(env_prior):
    """The frozen DDPG with the default loop options, N_EP episodes: (agent, its _run).
    One compiled program for the per-step rule and the defaults of time_limit and
    noise_reset (the floor only changes lambda)."""
    env, prior = env_prior
    agent = _frozen(env)
    return agent, _run(agent, prior, lam_floor=12.0, lam_floor_episodes=2.0)


def _noise(agent, ts, data):
    """The exploration noise of every stored step, [E, T]: u_rl - mu(obs), the actor being
    frozen."""
    return (data.u_rl - np.asarray(agent.policy(ts.actor, jnp.asarray(data.obs))))[:, 0].reshape(
        -1, T)


def test_per_step_lambda_is_the_rule_on_the_previous_target_td_error(default_run):
    agent, (h, ts, m, data) = default_run
    lam = data.lam.reshape(N_EP, T)
    rule = _rule_from_transitions(agent, ts, h, data)  # rule[e, t] is for step t + 1
    np.testing.assert_allclose(lam[0], 10.0)  # warm-up episode: lam_warmup throughout
    np.testing.assert_allclose(lam[1:, 0], 10.0)  # every episode's first step: lam_warmup
    np.testing.assert_allclose(lam[1, 1:], np.maximum(rule[1, :-1], 12.0), rtol=1e-5)  # floor
    np.testing.assert_allclose(lam[2, 1:], rule[2, :-1], rtol=1e-5, atol=1e-6)  # floor over
    assert (rule[2, :-1] < 12.0).any()  # (so the floor did something in episode 1)
    # what the adaptive rule saw, per episode
    td_abs = np.abs(np.log1p(-rule / 15.0) / 0.3)  # invert the rule: |td|
    np.testing.assert_allclose(m["td_abs_mean"][2], td_abs[2, :-1].mean(), rtol=1e-3)
    np.testing.assert_allclose(m["lam_sat_frac"][0], 0.0)  # 10 < 0.9 * 15
    np.testing.assert_allclose(m["lam_mean"], lam.mean(axis=1), rtol=1e-5)


def test_episode_mean_lambda_is_the_previous_episodes_mean_rule(env_prior):
    env, prior = env_prior
    agent = _frozen(env, lam_schedule="episode_mean")
    h, ts, _, data = _run(agent, prior, lam_floor=14.0, lam_floor_episodes=2.0)
    lam = data.lam.reshape(N_EP, T)
    rule = _rule_from_transitions(agent, ts, h, data)
    for e in range(N_EP):  # one lambda per episode
        np.testing.assert_allclose(lam[e], lam[e, 0])
    assert lam[0, 0] == pytest.approx(10.0)  # episode 0 < warmup_episodes: lam_warmup
    assert lam[1, 0] == pytest.approx(max(14.0, rule[0, :-1].mean()), rel=1e-5)  # floored
    assert lam[2, 0] == pytest.approx(rule[1, :-1].mean(), rel=1e-5)  # the plain mean
    assert rule[1, :-1].mean() < 14.0
    # the functions themselves, on numbers
    hp = hparams(DDPGConfig(), **{**HP, "warmup_episodes": 3.0, "lam_floor": 2.0,
                                  "lam_floor_episodes": 5.0}).mixing
    assert float(episode_lambda(hp, jnp.float32(0.5), 2)) == 10.0
    assert float(episode_lambda(hp, jnp.float32(0.5), 4)) == 2.0
    assert float(episode_lambda(hp, jnp.float32(0.5), 5)) == 0.5
    fixed = hparams(DDPGConfig(), **{**HP, "adaptive": 0.0}).mixing
    state = LambdaState(jnp.float32(6.0))
    assert float(step_lambda(fixed, state, jnp.float32(3.0), 4, 9, True, "episode_mean")[0]) == 4.0


def test_time_limit_terminal_stores_the_last_step_as_terminal(env_prior, default_run):
    env, prior = env_prior
    runs = {"bootstrap": default_run[1][3], "terminal": _run(_frozen(env, time_limit="terminal"),
                                                             prior)[3]}
    for option, expected in (("bootstrap", 0.0), ("terminal", 1.0)):
        terminated = runs[option].terminated.reshape(N_EP, T)  # every episode runs T steps
        assert np.all(terminated[:, -1] == expected), option
        assert not terminated[:, :-1].any(), option


def test_noise_never_reset_carries_the_ou_state_into_the_next_episode(env_prior, default_run):
    env, prior = env_prior
    never = _frozen(env, noise_reset="never")
    runs = {"episode": default_run[1], "never": _run(never, prior, adaptive=0.0, lam=0.0)}
    one_step = 4 * 0.3 * np.sqrt(0.01)  # 4 sigma of one OU increment from 0
    for option, (_, ts, _, data) in runs.items():
        noise = _noise(default_run[0] if option == "episode" else never, ts, data)
        ou_end, first = noise[:-1, -1], noise[1:, 0]  # each episode's last, the next's first
        if option == "episode":  # the OU state restarts from 0 and is never stored
            assert np.all(np.asarray(ts.ou) == 0.0) and np.all(np.abs(first) < one_step)
        else:
            np.testing.assert_allclose(np.asarray(ts.ou), noise[-1:, -1], rtol=1e-5)  # stored
            assert np.all(np.abs(ou_end) > 0.0)
            np.testing.assert_allclose(first, ou_end * (1 - 0.15 * 0.01), atol=one_step)


def test_train_start_more_than_batch_waits_one_more_transition(env_prior):
    env, prior = env_prior
    counts = {}
    for option in ("batch", "more_than_batch"):
        agent = _agent(env, buffer_size=200, batch_size=10, train_start=option)
        h = hparams(agent.config, **HP)
        ts = agent.init(jax.random.PRNGKey(1), h)
        ts, _ = jax.jit(agent.run_episode)(ts, h, prior, 0)
        counts[option] = int(ts.critic_opt[0].count)  # Adam steps taken
    assert counts == {"batch": T - 9, "more_than_batch": T - 10}


def test_train_on_executed_critic_target_and_actor_see_the_executed_action(env_prior):
    """With a huge stored lambda the executed action is the prior's, whatever mu says:
    the target bootstraps at clip(prior(s')), and the actor's gradient vanishes."""
    env, prior = env_prior
    agent = _agent(env, buffer_size=64, batch_size=8, train_on="executed")
    h = hparams(agent.config, **HP)
    ts = agent.init(jax.random.PRNGKey(2), h)
    k = jax.random.split(jax.random.PRNGKey(3), 4)
    obs = jax.random.normal(k[0], (8, 4)) * 0.1
    nxt = jax.random.normal(k[1], (8, 4)) * 0.1
    u_rl = jax.random.normal(k[2], (8, 1))
    u_prior = jax.vmap(prior)(obs)
    big = jnp.full((8,), 1e6)
    action = agent.executed_action(u_rl, u_prior, big)
    batch = replay.Transition(obs, u_rl, u_prior, action, jnp.ones(8), nxt, jnp.zeros(8), big)
    loss, q = agent.critic_loss(ts.critic, ts, batch, h, prior)
    a_next = jnp.clip(jax.vmap(prior)(nxt), agent.low[None], agent.high[None])
    y = 1.0 + 0.99 * agent.critic.apply(ts.target_critic, nxt, a_next)
    np.testing.assert_allclose(q, agent.critic.apply(ts.critic, obs, action), rtol=1e-6)
    np.testing.assert_allclose(loss, jnp.mean((q - y) ** 2), rtol=1e-5)
    grad = jax.grad(agent.actor_loss)(ts.actor, ts.critic, batch)
    assert max(float(jnp.abs(g).max()) for g in jax.tree.leaves(grad)) < 1e-4
    with pytest.raises(ValueError, match="needs the prior"):
        agent.critic_loss(ts.critic, ts, batch, h)
    plain = _agent(env, buffer_size=64, batch_size=8)
    grad = jax.grad(plain.actor_loss)(ts.actor, ts.critic, batch)
    assert max(float(jnp.abs(g).max()) for g in jax.tree.leaves(grad)) > 1e-3


@pytest.mark.parametrize(("field", "value"), [("time_limit", "stop"), ("noise_reset", "always"),
                                              ("train_start", "now"), ("lam_schedule", "mean")])
def test_loop_options_are_checked_choices(field, value):
    """Each choice is checked in one place, the struct's create, also for a config built
    by replacing a field (validate builds the section again)."""
    cfg = config_lib.load("tests/configs/tiny.yaml")
    import dataclasses

    where = "mixing" if field == "lam_schedule" else "ddpg"
    section = cfg.mixing if where == "mixing" else cfg.ddpg
    bad = dataclasses.replace(cfg, **{where: section.replace(**{field: value})})
    with pytest.raises(config_lib.ConfigError, match=f"{where}.{field}: expected one of"):
        config_lib.validate(bad)
    with pytest.raises(config_lib.ConfigError, match=f"{where}.{field}: expected one of"):
        (DDPGConfig.create(**{field: value}) if where == "ddpg"
         else DDPGConfig.create(mixing={field: value}))
    ppo = dataclasses.replace(cfg, algo="ppo", mixing=cfg.mixing.replace(
        lam_schedule="episode_mean"))
    with pytest.raises(config_lib.ConfigError, match=r"mixing\.lam_schedule: expected"
                       r" 'per_step' with ppo"):
        config_lib.validate(ppo)
