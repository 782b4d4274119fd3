"""TD3 and SAC: the target by hand, the delayed update, the squashed log-probability, the
temperature's gradient, the executed action, the config errors, and one tiny sweep each
(one compiled program, a grid element equal to a single run, a resume bit for bit)."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest
from scipy.stats import norm

import envs_jax
from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.fields import ConfigError
from corerl_jax.learners import hparams, replay, squashed
from corerl_jax.learners.networks import Critic
from corerl_jax.learners.sac import SAC, SACConfig
from corerl_jax.learners.td3 import TD3, TD3Config
from corerl_jax.learners.twin import first_critic
from corerl_jax.mixing import mix
from corerl_jax.priors.cartpole import cartpole_prior
from tests.caches import counted_compiles
from tests.resume import resumed_after_first_chunk

B = 6  # batch of the hand-checked steps


@pytest.fixture(scope="module")
def cartpole():
    return envs_jax.make("cartpole"), cartpole_prior("hinf")


def _batch(env, key, n=B) -> replay.Transition:
    """``n`` random transitions in the cartpole's ranges, half of them terminal."""
    ks = jax.random.split(key, 5)
    obs = jax.random.normal(ks[0], (n, env.observation_size))
    u = jax.random.uniform(ks[1], (n, env.action_size), minval=-10.0, maxval=10.0)
    return replay.Transition(obs=obs, u_rl=u, u_prior=-u, action=0.5 * u,
                             reward=jax.random.normal(ks[2], (n,)),
                             next_obs=jax.random.normal(ks[3], (n, env.observation_size)),
                             terminated=(jnp.arange(n) % 2).astype(jnp.float32),
                             lam=jnp.full((n,), 2.0))


def _filled(agent, ts, key):
    """``ts`` with its buffer holding one batch of random transitions."""
    data = _batch(agent.env, key, agent.config.batch_size)
    buf = ts.buffer
    for i in range(agent.config.batch_size):
        buf = replay.add(buf, jax.tree.map(lambda x, i=i: x[i], data))
    return ts.replace(buffer=buf)


def _critic_by_hand(params, k, obs, act):
    """The k-th of the twin critics, as a plain DDPG critic on its slice of the params."""
    one = {"params": jax.tree.map(lambda x: x[k], params["params"]["VmapCritic_0"])}
    return np.asarray(Critic(hidden=(16, 16)).apply(one, obs, act))


# --- TD3 ---------------------------------------------------------------------------------
def test_td3_target_is_the_min_over_twin_targets_at_the_clipped_smoothed_action(cartpole):
    env, _ = cartpole
    cfg = TD3Config.create(hidden=[16, 16], batch_size=B, buffer_size=B)
    agent = TD3(env, cfg, eval_every=0)
    # large smoothing noise, so that the clip at noise_clip bites on some samples
    hp = hparams(cfg, policy_noise=1.0, noise_clip=0.5, gamma=0.9)
    ts = agent.init(jax.random.PRNGKey(0), hp)
    # targets unlike the online nets: the twins differ and the target is not the online one
    ts = ts.replace(target_critic=agent.init(jax.random.PRNGKey(1), hp).critic)
    batch, key = _batch(env, jax.random.PRNGKey(2)), jax.random.PRNGKey(3)
    y = np.asarray(agent.target(ts, hp, batch, key))

    half = 10.0  # the cartpole's force bound, (high - low) / 2
    mu = np.asarray(agent.policy(ts.target_actor, batch.next_obs))
    eps = np.asarray(jax.random.normal(key, mu.shape))
    assert np.any(np.abs(eps) > 0.5)  # the clip matters for this draw
    a_next = np.clip(mu + np.clip(1.0 * half * eps, -0.5 * half, 0.5 * half), -half, half)
    q1, q2 = (_critic_by_hand(ts.target_critic, k, batch.next_obs, a_next) for k in (0, 1))
    assert np.max(np.abs(q1 - q2)) > 1e-4  # two critics, not one
    want = np.asarray(batch.reward) + 0.9 * (1.0 - np.asarray(batch.terminated)) * np.minimum(
        q1, q2)
    np.testing.assert_allclose(y, want, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(y[1::2], np.asarray(batch.reward)[1::2])  # terminal: y = r


@pytest.mark.parametrize("delay", [2, 3])
def test_td3_actor_and_targets_move_only_every_policy_delay_critic_updates(cartpole, delay):
    env, _ = cartpole
    cfg = TD3Config.create(hidden=[16, 16], batch_size=8, buffer_size=8)
    agent = TD3(env, cfg, eval_every=0)
    hp = hparams(cfg, policy_delay=delay)
    ts = _filled(agent, agent.init(jax.random.PRNGKey(0), hp), jax.random.PRNGKey(1))
    learn = jax.jit(agent.learn)
    same = lambda a, b: all(jax.tree.leaves(jax.tree.map(np.array_equal, a, b)))  # noqa: E731
    # no update where do_update is false: nothing moves, the counter neither
    held, *_ = learn(ts, hp, jax.random.PRNGKey(9), jnp.array(False))
    assert same(held, ts)
    for k in range(2 * delay + 1):
        new, *_ = learn(ts, hp, jax.random.PRNGKey(10 + k), jnp.array(True))
        assert int(new.n_updates) == k + 1
        assert not same(new.critic, ts.critic)  # the critics learn at every update
        moved = k % delay == 0
        for name in ("actor", "actor_opt", "target_actor", "target_critic"):
            assert same(getattr(new, name), getattr(ts, name)) is not moved, (k, name)
        ts = new


@pytest.mark.parametrize("delay", [2, 3])
def test_td3_delay_clock_steps_moves_the_actor_on_the_loops_clock_not_the_runs_counter(
        cartpole, delay):
    """``delay_clock: steps``: the actor and targets move on every ``delay``-th env step of
    the loop (``clock + 1``), whatever the run's own update counter says (here it starts
    at 1, out of phase); with no clock (a host loop of one run) the run's ``env_steps``."""
    env, _ = cartpole
    cfg = TD3Config.create(hidden=[16, 16], batch_size=8, buffer_size=8, policy_delay=delay,
                           delay_clock="steps")
    agent = TD3(env, cfg, eval_every=0)
    hp = hparams(cfg)
    ts = _filled(agent, agent.init(jax.random.PRNGKey(0), hp), jax.random.PRNGKey(1))
    ts = ts.replace(n_updates=jnp.ones((), jnp.int32))
    learn = jax.jit(agent.learn)
    same = lambda a, b: all(jax.tree.leaves(jax.tree.map(np.array_equal, a, b)))  # noqa: E731
    for clock in range(2 * delay + 1):
        new, *_ = learn(ts, hp, jax.random.PRNGKey(10 + clock), jnp.array(True),
                        clock=jnp.asarray(clock))
        assert not same(new.critic, ts.critic)
        moved = (clock + 1) % delay == 0
        for name in ("actor", "actor_opt", "target_actor", "target_critic"):
            assert same(getattr(new, name), getattr(ts, name)) is not moved, (clock, name)
        ts = new
    for steps in (delay, delay + 1):
        new, *_ = learn(ts.replace(env_steps=jnp.asarray(steps, jnp.int32)), hp,
                        jax.random.PRNGKey(3), jnp.array(True))
        assert same(new.actor, ts.actor) is (steps % delay != 0)


@pytest.mark.parametrize(("clock", "real_branch"), [("steps", True), ("updates", False)])
def test_under_vmap_only_the_loops_clock_keeps_the_delayed_step_a_real_branch(
        cartpole, clock, real_branch):
    """Why ``delay_clock: steps`` is faster in a sweep: vmapped over runs with the clock
    unbatched, the delayed actor step stays a ``cond`` (taken once per ``policy_delay``
    steps for the whole grid); on the runs' own counters vmap turns it into a select that
    computes both branches at every update."""
    env, _ = cartpole
    cfg = TD3Config.create(hidden=[16, 16], batch_size=8, buffer_size=8, delay_clock=clock)
    agent = TD3(env, cfg, eval_every=0)
    hp = hparams(cfg)
    ts = jax.vmap(lambda k: agent.init(k, hp))(jax.random.split(jax.random.PRNGKey(0), 3))
    hps = jax.tree.map(lambda x: jnp.stack([x] * 3), hp)
    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    f = jax.vmap(lambda t, h, k, c: agent.learn(t, h, k, jnp.array(True), clock=c),
                 in_axes=(0, 0, 0, None))
    jaxpr = str(jax.make_jaxpr(f)(ts, hps, keys, jnp.asarray(5)))
    assert ("cond[" in jaxpr) is real_branch


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_a_learn_written_without_the_clock_still_runs_in_the_loop(cartpole, algo):
    """A user's subclass whose ``learn`` has the old signature (no ``clock``) is called
    as before; TD3's own ``learn`` takes the loop's clock."""
    env, prior = cartpole
    base, config = (TD3, TD3Config) if algo == "td3" else (SAC, SACConfig)

    class Mine(base):
        def learn(self, ts, hp, key, do_update, prior=None):
            return super().learn(ts, hp, key, do_update, prior)

    cfg = config.create(hidden=[8, 8], batch_size=8, buffer_size=64)
    assert base(env, cfg).learn_takes_clock is (algo == "td3")
    agent = Mine(env, cfg, eval_every=0)
    assert not agent.learn_takes_clock
    ts, m = agent.train(jax.random.PRNGKey(0), hparams(cfg), prior, 1)
    assert np.isfinite(float(m["critic_loss"][0])) and int(ts.env_steps) > 8


def test_the_first_critic_alone_is_the_twins_first(cartpole):
    """TD3's actor loss evaluates ``Q_1`` alone; it is the twin's first up to the order of
    XLA's sums (bit for bit on the TD3 configs' sweeps, not in every shape)."""
    env, _ = cartpole
    for layer in (1, 2):
        cfg = TD3Config.create(hidden=[16, 8], batch_size=8, buffer_size=8,
                               critic_action_layer=layer, last_layer_init="default")
        agent = TD3(env, cfg, eval_every=0)
        params = agent.init(jax.random.PRNGKey(layer), hparams(cfg)).critic
        obs = jax.random.normal(jax.random.PRNGKey(2), (B, 4))
        act = jax.random.normal(jax.random.PRNGKey(3), (B, 1))
        np.testing.assert_allclose(first_critic(agent.critic, params, obs, act),
                                   agent.critic.apply(params, obs, act)[0], rtol=1e-6,
                                   atol=1e-7)
        other = agent.critic.apply(params, obs, act)[1]
        assert np.max(np.abs(first_critic(agent.critic, params, obs, act) - other)) > 1e-3


def test_td3_exploration_is_clipped_gaussian_and_evaluation_the_deterministic_mix(cartpole):
    env, prior = cartpole
    cfg = TD3Config.create(hidden=[16, 16], batch_size=8, buffer_size=8)
    agent = TD3(env, cfg, eval_every=0)
    hp = hparams(cfg, lam=3.0, exploration_noise=5.0)
    ts = agent.init(jax.random.PRNGKey(0), hp)
    obs, key = jnp.array([0.1, -0.2, 0.3, 0.05]), jax.random.PRNGKey(4)
    zero = jnp.zeros(())
    a = agent.act(ts, hp, prior, obs, obs, zero, zero, 1, 0, key, explore=True)
    mu = agent.policy(ts.actor, obs)
    eps = jax.random.normal(key, mu.shape)
    np.testing.assert_allclose(a.u_rl, np.clip(mu + 5.0 * 10.0 * eps, -10, 10), rtol=1e-6)
    e = agent.act(ts, hp, prior, obs, obs, zero, zero, 1, 0, key, explore=False)
    np.testing.assert_allclose(e.mixed, np.clip(mix(mu, prior(obs), 3.0), -10, 10), rtol=1e-6)


@pytest.mark.parametrize("algo", ["ddpg", "td3", "sac"])
def test_random_steps_act_uniformly_over_the_bounds_then_the_policy_takes_over(cartpole, algo):
    """``random_steps: R``: the first R env steps of a RUN (counted across episodes, not
    within one) store a learner action spread over the whole force range; from step R on
    it is the policy's own (TD3 and DDPG without noise: exactly ``mu(s)``; SAC's samples
    from its narrow initial policy). No update runs (the batch exceeds the steps), so the
    policy is the initial one throughout; the executed action is still the mix at λ."""
    env, prior = cartpole
    R, episodes = 150, 2  # R spans the first episode and half of the second (100 steps each)
    from corerl_jax.learners.ddpg import DDPG, DDPGConfig
    make = {"ddpg": (DDPG, DDPGConfig, {"noise_sigma": 0.0}),
            "td3": (TD3, TD3Config, {"exploration_noise": 0.0}), "sac": (SAC, SACConfig, {})}
    learner, config, quiet = make[algo]
    cfg = config.create(hidden=[16, 16], batch_size=256, buffer_size=256, random_steps=R)
    agent = learner(env, cfg, eval_every=0)
    hp = hparams(cfg, lam=2.0, **quiet)
    ts, _ = agent.train(jax.random.PRNGKey(5), hp, prior, episodes)
    n = int(ts.buffer.size)
    assert n > R + 20  # the second episode ran past the random phase
    data = jax.tree.map(lambda x: np.asarray(x[:n]), ts.buffer.data)
    u, mu = data.u_rl[:, 0], np.asarray(agent.policy(ts.actor, data.obs))[:, 0]
    first, rest = u[:R], u[R:]
    assert first.min() < -8.0 and first.max() > 8.0  # uniform over [-10, 10]
    assert np.mean(np.abs(first) > 6.0) > 0.25  # (0.4 for a uniform draw)
    assert np.all(np.abs(first - mu[:R]) > 0) and np.all(np.abs(first) <= 10.0)
    if algo == "sac":
        assert np.mean(np.abs(rest) > 6.0) < 0.05  # the initial policy's samples stay near 0
    else:
        np.testing.assert_allclose(rest, mu[R:], rtol=1e-5, atol=1e-6)
    want = np.clip(np.asarray(jax.vmap(mix)(data.u_rl, data.u_prior, data.lam)), -10, 10)
    np.testing.assert_allclose(data.action, want, rtol=1e-5, atol=1e-5)


# --- SAC's squashing -----------------------------------------------------------------------
def test_the_stable_tanh_correction_equals_the_naive_one_and_stays_finite():
    u = jnp.linspace(-4.0, 4.0, 81)
    np.testing.assert_allclose(squashed.log_one_minus_tanh_sq(u),
                               np.log1p(-np.tanh(np.asarray(u, np.float64)) ** 2), atol=1e-5)
    far = squashed.log_one_minus_tanh_sq(jnp.array([-30.0, 30.0]))
    naive = jnp.log(1.0 - jnp.tanh(jnp.array([-30.0, 30.0])) ** 2)
    assert np.all(np.isinf(naive)) and np.all(np.isfinite(far))
    np.testing.assert_allclose(far, 2 * (math.log(2) - 30.0), rtol=1e-6)  # -> 2 log 2 - 2|u|


@pytest.mark.parametrize(("mean", "log_std"), [(0.0, 0.0), (0.7, -1.0), (-1.2, 0.5)])
def test_the_squashed_log_prob_is_the_derivative_of_the_squashed_cdf(mean, log_std):
    """Change of variables checked independently: ``y = tanh(u)`` has the CDF
    ``Phi((atanh(y) - mean) / std)``; its finite-difference derivative is the density."""
    std = math.exp(log_std)
    y = np.linspace(-0.98, 0.98, 41)
    h = 1e-5
    cdf = lambda v: norm.cdf((np.arctanh(v) - mean) / std)  # noqa: E731
    density = (cdf(y + h) - cdf(y - h)) / (2 * h)
    u = jnp.asarray(np.arctanh(y), jnp.float32)[:, None]
    got = np.exp(np.asarray(squashed.log_prob(u, jnp.full_like(u, mean),
                                              jnp.full_like(u, log_std)), np.float64))
    np.testing.assert_allclose(got, density, rtol=2e-3)
    # two dimensions: the log-densities add
    u2 = jnp.stack([u[:, 0], u[::-1, 0]], axis=-1)
    lp2 = squashed.log_prob(u2, jnp.full_like(u2, mean), jnp.full_like(u2, log_std))
    lp1 = squashed.log_prob(u, jnp.full_like(u, mean), jnp.full_like(u, log_std))
    np.testing.assert_allclose(lp2, lp1 + lp1[::-1], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("rule", ["tanh", "clip"])
def test_the_log_std_head_is_kept_in_its_range_by_its_rule(rule):
    """``log_std: tanh`` squashes the head into ``[log_std_min, 2]``, ``clip`` clips it
    there (its value unchanged inside): the head's raw output by hand, both rules."""
    actor = squashed.SquashedGaussianActor(hidden=(8,), action_size=3, small_init=False,
                                           log_std=rule, log_std_min=-10.0)
    obs = 30.0 * jax.random.normal(jax.random.PRNGKey(0), (64, 4))  # wide raw outputs
    params = actor.init(jax.random.PRNGKey(1), obs)
    _, log_std = actor.apply(params, obs)
    p = jax.tree.map(np.asarray, params["params"])
    h = np.maximum(np.asarray(obs) @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"][None], 0)
    raw = h @ p["Dense_2"]["kernel"] + p["Dense_2"]["bias"][None]
    assert raw.min() < -10.0 and raw.max() > 2.0  # both bounds matter for this draw
    squash = -10.0 + 0.5 * 12.0 * (np.tanh(raw) + 1.0)
    want = np.clip(raw, -10.0, 2.0) if rule == "clip" else squash
    np.testing.assert_allclose(log_std, want, rtol=1e-5, atol=1e-5)


def test_a_sample_carries_the_log_prob_of_its_own_value():
    key = jax.random.PRNGKey(0)
    mean, log_std = jnp.full((1000, 1), 0.3), jnp.full((1000, 1), -0.5)
    y, logp = squashed.sample(key, mean, log_std)
    assert float(jnp.max(jnp.abs(y))) < 1.0
    np.testing.assert_allclose(logp, squashed.log_prob(jnp.arctanh(y), mean, log_std),
                               rtol=1e-3, atol=1e-3)


# --- SAC's temperature ---------------------------------------------------------------------
@pytest.mark.parametrize("form", ["log_alpha", "alpha"])
def test_the_temperature_gradient_by_hand(cartpole, form):
    agent = SAC(cartpole[0], SACConfig.create(hidden=[8, 8], batch_size=4, buffer_size=4,
                                              alpha_loss=form))
    logp = jnp.array([-0.5, 0.3])  # entropy estimate 0.1, above a target of -1
    target = -1.0
    log_alpha = jnp.log(2.0)
    loss, grad = jax.value_and_grad(agent.alpha_loss)(log_alpha, logp, target)
    if form == "log_alpha":  # d/dlog_alpha of -log_alpha (mean logp + target) = 1.1
        np.testing.assert_allclose(grad, 1.1, rtol=1e-6)
        np.testing.assert_allclose(loss, 1.1 * math.log(2.0), rtol=1e-6)
    else:  # d/dlog_alpha of -alpha (mean logp + target) = alpha * 1.1, alpha = 2
        np.testing.assert_allclose(grad, 2.0 * 1.1, rtol=1e-6)
        np.testing.assert_allclose(loss, 2.0 * 1.1, rtol=1e-6)
    # entropy below the target: the gradient is negative, descent raises alpha
    assert float(jax.grad(agent.alpha_loss)(log_alpha, jnp.array([2.0, 3.0]), target)) < 0


def test_sac_actor_first_steps_the_actor_on_the_old_critics_and_targets_the_new_actor(
        cartpole):
    """``update_order: actor_first`` (rejax's): the actor's step is the one
    ``critic_first`` would take on the critics BEFORE their step, and the critics' step is
    the one taken with the updated actor in their target; the default order is unchanged."""
    env, _ = cartpole
    kw = {"hidden": [16, 16], "batch_size": 8, "buffer_size": 8}
    first, default = (SAC(env, SACConfig.create(**kw, update_order=o), eval_every=0)
                      for o in ("actor_first", "critic_first"))
    hp = hparams(first.config)
    ts = _filled(first, first.init(jax.random.PRNGKey(0), hp), jax.random.PRNGKey(1))
    key = jax.random.PRNGKey(2)
    a_new, *_ = first.learn(ts, hp, key, jnp.array(True))
    d_new, *_ = default.learn(ts, hp, key, jnp.array(True))
    assert not np.allclose(a_new.actor["params"]["Dense_0"]["kernel"],
                           d_new.actor["params"]["Dense_0"]["kernel"], atol=0, rtol=0)
    # the actor-first step, rebuilt: the actor's step on the critics before theirs ...
    k_batch, k_next, k_actor = jax.random.split(key, 3)
    batch = replay.sample(ts.buffer, k_batch, 8)
    g = jax.grad(lambda p: first.actor_loss(p, ts.critic, batch, 1.0, k_actor)[0])(ts.actor)
    upd, _ = optax.adam(hp.actor_lr).update(g, ts.actor_opt, ts.actor)
    actor = optax.apply_updates(ts.actor, upd)
    # ... then the critics' step, their target sampled from that new actor
    g = jax.grad(lambda c: first.critic_loss(c, ts.replace(actor=actor), batch, hp,
                                             k_next)[0])(ts.critic)
    upd, _ = optax.adam(hp.critic_lr).update(g, ts.critic_opt, ts.critic)
    critic = optax.apply_updates(ts.critic, upd)
    for got, want in ((a_new.actor, actor), (a_new.critic, critic)):
        for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-7)


@pytest.mark.parametrize("learn_alpha", [True, False])
def test_one_sac_step_moves_log_alpha_against_the_entropy_gap(cartpole, learn_alpha):
    env, _ = cartpole
    cfg = SACConfig.create(hidden=[16, 16], batch_size=8, buffer_size=8, learn_alpha=learn_alpha)
    agent = SAC(env, cfg, eval_every=0)
    hp = hparams(cfg, alpha=0.5, alpha_lr=1e-2, target_entropy_per_dim=-1.0)
    ts = _filled(agent, agent.init(jax.random.PRNGKey(0), hp), jax.random.PRNGKey(1))
    np.testing.assert_allclose(ts.log_alpha, math.log(0.5), rtol=1e-6)
    new, _, _, alpha, entropy = jax.jit(agent.learn)(ts, hp, jax.random.PRNGKey(2),
                                                     jnp.array(True))
    np.testing.assert_allclose(alpha, 0.5, rtol=1e-6)  # the step used alpha before its update
    step = float(new.log_alpha - ts.log_alpha)
    if not learn_alpha:
        assert step == 0.0
        return
    # grad = entropy - target; Adam's first step is lr * sign(grad)
    gap = float(entropy) - (-1.0)
    np.testing.assert_allclose(step, -1e-2 * np.sign(gap), rtol=1e-3)


def test_sac_explores_by_sampling_and_evaluates_the_mixed_mean_action(cartpole):
    env, prior = cartpole
    cfg = SACConfig.create(hidden=[16, 16], batch_size=8, buffer_size=8)
    agent = SAC(env, cfg, eval_every=0)
    hp = hparams(cfg, lam=2.0)
    ts = agent.init(jax.random.PRNGKey(0), hp)
    obs, key, zero = jnp.array([0.1, -0.2, 0.3, 0.05]), jax.random.PRNGKey(4), jnp.zeros(())
    a = agent.act(ts, hp, prior, obs, obs, zero, zero, 1, 0, key, explore=True)
    want, _ = agent.sample_action(ts.actor, obs, key)
    np.testing.assert_allclose(a.u_rl, want, rtol=1e-6)
    np.testing.assert_allclose(a.mixed, np.clip(mix(a.u_rl, prior(obs), 2.0), -10, 10),
                               rtol=1e-6)
    e = agent.act(ts, hp, prior, obs, obs, zero, zero, 1, 0, key, explore=False)
    mean, _ = agent.actor.apply(ts.actor, obs)
    np.testing.assert_allclose(e.u_rl, 10.0 * np.tanh(mean), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_critic_action_layer_1_feeds_the_action_at_the_critics_input(cartpole, algo):
    """``critic_action_layer: 1`` (the TD3 and SAC papers' critic, rejax's): each twin is
    ``W2 relu(W1 relu(W0 [s, a]))``, checked by hand; the default keeps DDPG's shape."""
    env, _ = cartpole
    make = (TD3, TD3Config) if algo == "td3" else (SAC, SACConfig)
    o, a = env.observation_size, env.action_size
    default = make[0](env, make[1].create(hidden=(16, 8), buffer_size=8, batch_size=4))
    p2 = default.init(jax.random.PRNGKey(0), default.config).critic["params"]["VmapCritic_0"]
    assert p2["Dense_0"]["kernel"].shape == (2, o, 16)  # the action enters at the 2nd layer
    assert p2["Dense_1"]["kernel"].shape == (2, 16 + a, 8)
    cfg = make[1].create(hidden=(16, 8), buffer_size=8, batch_size=4, critic_action_layer=1)
    agent = make[0](env, cfg)
    params = agent.init(jax.random.PRNGKey(0), cfg).critic
    p1 = params["params"]["VmapCritic_0"]
    assert p1["Dense_0"]["kernel"].shape == (2, o + a, 16)
    assert p1["Dense_1"]["kernel"].shape == (2, 16, 8)
    batch = _batch(env, jax.random.PRNGKey(1))
    q = np.asarray(agent.critic.apply(params, batch.obs, batch.u_rl))
    for k in range(2):
        def dense(h, name, k=k):
            return h @ np.asarray(p1[name]["kernel"][k]) + np.asarray(p1[name]["bias"][k])
        h = np.maximum(dense(np.concatenate([batch.obs, batch.u_rl], -1), "Dense_0"), 0)
        by_hand = dense(np.maximum(dense(h, "Dense_1"), 0), "Dense_2")[:, 0]
        np.testing.assert_allclose(q[k], by_hand, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("algo", ["td3", "sac"])
def test_last_layer_init_default_starts_the_output_layers_at_flax_default(cartpole, algo):
    """``last_layer_init: default`` (rejax's networks): the actor's and the twin critics'
    output kernels are flax's LeCun-normal (std sqrt(1/fan_in)), not uniform ±3e-3; the
    default keeps them small and leaves the hidden layers as they were."""
    env, _ = cartpole
    make = (TD3, TD3Config) if algo == "td3" else (SAC, SACConfig)
    key = jax.random.PRNGKey(0)
    kw = {"hidden": (64, 32), "buffer_size": 8, "batch_size": 4}
    small = make[0](env, make[1].create(**kw)).init(key, make[1].create(**kw))
    cfg = make[1].create(**kw, last_layer_init="default")
    wide = make[0](env, cfg).init(key, cfg)
    crit_s, crit_w = (t.critic["params"]["VmapCritic_0"] for t in (small, wide))
    assert np.max(np.abs(crit_s["Dense_2"]["kernel"])) <= 3e-3
    std = np.std(np.asarray(crit_w["Dense_2"]["kernel"]))
    assert 0.5 / math.sqrt(32) < std < 1.5 / math.sqrt(32)
    np.testing.assert_array_equal(crit_s["Dense_0"]["kernel"], crit_w["Dense_0"]["kernel"])
    heads = ["Dense_2"] if algo == "td3" else ["Dense_2", "Dense_3"]
    for head in heads:
        assert np.max(np.abs(small.actor["params"][head]["kernel"])) <= 3e-3
        assert np.max(np.abs(wide.actor["params"][head]["kernel"])) > 3e-2


# --- config ------------------------------------------------------------------------------
@pytest.mark.parametrize(("algo", "section", "match"), [
    ("td3", {"policy_delay": 0}, r"td3\.policy_delay: expected a value > 0"),
    ("td3", {"noise_clip": -1.0}, r"td3\.noise_clip: expected a value >= 0"),
    ("td3", {"policy_delay": 1.5}, r"td3\.policy_delay: expected an integer"),
    ("sac", {"alpha": 0.0}, r"sac\.alpha: expected a value > 0"),
    ("sac", {"train_on": "mixed"}, r"sac\.train_on: expected one of \['u_rl', 'executed'\]"),
    ("sac", {"learn_alpha": "yes"}, r"sac\.learn_alpha: expected true or false"),
    ("sac", {"batch_size": 10, "buffer_size": 5}, r"sac\.batch_size \(10\) must not exceed"),
    ("td3", {"lam_max": 3.0}, r"td3\.lam_max: moved; write mixing\.lam_max"),
    ("td3", {"critic_action_layer": 3}, r"td3\.critic_action_layer: expected one of \[2, 1\]"),
    ("sac", {"critic_action_layer": True}, r"sac\.critic_action_layer: expected an integer"),
    ("td3", {"random_steps": -1}, r"td3\.random_steps: expected a value >= 0"),
    ("sac", {"random_steps": 2.5}, r"sac\.random_steps: expected an integer"),
    ("ddpg", {"random_steps": -3}, r"ddpg\.random_steps: expected a value >= 0"),
    ("td3", {"delay_clock": "episodes"},
     r"td3\.delay_clock: expected one of \['updates', 'steps'\]"),
    ("sac", {"alpha_loss": "entropy"},
     r"sac\.alpha_loss: expected one of \['log_alpha', 'alpha'\]"),
    ("sac", {"update_order": "both"},
     r"sac\.update_order: expected one of \['critic_first', 'actor_first'\]"),
    ("sac", {"log_std": "softplus"}, r"sac\.log_std: expected one of \['tanh', 'clip'\]"),
    ("sac", {"log_std_min": 3.0}, r"sac\.log_std_min: expected a value below 2\.0"),
    ("td3", {"last_layer_init": "zero"},
     r"td3\.last_layer_init: expected one of \['small', 'default'\]"),
])
def test_bad_td3_and_sac_sections_are_one_line_errors(algo, section, match):
    with pytest.raises(ConfigError, match=match) as e:
        config_lib.from_dict({"algo": algo, algo: section})
    assert "\n" not in str(e.value)


def test_td3_and_sac_axes_are_their_traced_fields():
    assert "td3.policy_delay" in config_lib.axis_keys("td3")
    assert "sac.alpha" in config_lib.axis_keys("sac")
    assert "sac.learn_alpha" not in config_lib.axis_keys("sac")  # static
    cfg = config_lib.from_dict({"algo": "sac", "sweep": {"axes": {"sac.alpha_lr": [1e-4, 1e-3]}}})
    assert cfg.sweep.axes == {"sac.alpha_lr": (1e-4, 1e-3)}
    td3 = {"algo": "td3", "sweep": {"axes": {"td3.policy_delay": [1, 2]}}}
    assert config_lib.from_dict(td3).sweep.axes == {"td3.policy_delay": (1, 2)}
    with pytest.raises(ConfigError, match=r"td3\.policy_delay cannot be an axis with"
                       r" td3\.delay_clock: steps"):
        config_lib.from_dict({**td3, "td3": {"delay_clock": "steps"}})


# --- one tiny sweep each -------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_sweep():
    """``tiny_sweep(algo)``: tests/configs/tiny_{algo}.yaml swept once per module
    (``td3_steps``: tiny_td3.yaml with ``delay_clock: steps``)."""
    done = {}

    def get(algo):
        if algo not in done:
            cfg = config_lib.load(f"tests/configs/tiny_{algo.split('_')[0]}.yaml")
            if algo == "td3_steps":  # the delayed step on the loop's clock
                cfg = dataclasses.replace(cfg, td3=dataclasses.replace(cfg.td3,
                                                                       delay_clock="steps"))
            env = sweep_lib.make_env(cfg)
            sweep_lib.make_plan(cfg, sweep_lib.make_agent(cfg, env))
            prior = sweep_lib.make_prior(cfg, env)
            with counted_compiles() as count:
                out = sweep_lib.run(cfg, progress=False, log=lambda *_: None,
                                    compile_cache=False)
            done[algo] = cfg, env, prior, count, out
        return done[algo]

    return get


@pytest.mark.parametrize("algo", ["td3", "td3_steps", "sac"])
def test_tiny_sweep_is_one_program_and_a_grid_element_equals_a_single_run(algo, tiny_sweep):
    cfg, env, prior, count, out = tiny_sweep(algo)
    assert len(count) == 2, count  # init and the chunk program, reused by every chunk
    V, S, E = len(out.variants), cfg.sweep.seeds, cfg.sweep.episodes
    assert out.metrics["improvement"].shape == (V, S, E)
    assert np.all(np.isfinite(out.metrics["episode_return"]))
    assert np.all(out.metrics["diverged"] == 0)
    np.testing.assert_allclose(out.metrics["prior_return"][0], out.metrics["prior_return"][1])
    np.testing.assert_allclose(out.metrics["lam_mean"][1], 4.0, rtol=1e-6)
    if algo == "sac":
        assert np.all(out.metrics["alpha"][np.isfinite(out.metrics["alpha"])] > 0)
    agent = sweep_lib.make_agent(cfg, env)
    hp = jax.tree.map(lambda x: x[1 * S + 1], grid_lib.hparams(cfg, out.variants))
    _, m = jax.jit(agent.train, static_argnums=3)(grid_lib.run_key(cfg.sweep.seed, 1), hp,
                                                   prior, E)
    for name in ("episode_return", "prior_return", "critic_loss", "max_abs_theta"):
        np.testing.assert_allclose(out.metrics[name][1, 1], m[name], rtol=2e-3, atol=1e-3,
                                   err_msg=name)


def test_a_sac_sweep_interrupted_then_resumed_equals_uninterrupted(tmp_path, tiny_sweep):
    cfg, *_, whole = tiny_sweep("sac")
    resumed = resumed_after_first_chunk(cfg, tmp_path)
    for name in ("episode_return", "critic_loss", "alpha", "entropy", "eval_return"):
        np.testing.assert_array_equal(resumed.metrics[name], whole.metrics[name], err_msg=name)
