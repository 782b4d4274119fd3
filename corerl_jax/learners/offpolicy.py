"""The off-policy loop shared by DDPG, TD3 and SAC: acting, storing, learning, episodes.

One run steps one episode at a time; every step mixes the learner's action with the
prior's (:func:`corerl_jax.mixing.step_lambda`, the one λ schedule), stores the
transition in the run's replay buffer and takes one gradient step once the buffer holds
enough. What differs between the learners is small and is what a subclass of
:class:`OffPolicy` defines:

* ``init(key, hp)``: the run's state, a struct with at least ``actor``, ``critic``,
  ``buffer``, ``key``, ``env_steps`` and ``lam`` (the run's
  :class:`~corerl_jax.mixing.LambdaState`, :func:`~corerl_jax.mixing.init_lambda_state`);
* ``policy(actor_params, obs)``: the deterministic action (evaluation and probes);
* ``target_value(ts, obs)``: the value the adaptive λ's TD error is taken from;
* ``explore_action(ts, hp, obs, noise, key, explore)``: ``u_rl`` and the noise state;
* ``learn(ts, hp, key, do_update, prior)``: one gradient step, gated by ``do_update``,
  returning ``(state, *stats)`` in the order of ``update_metrics``; a ``learn`` with a
  ``clock`` parameter (TD3's ``delay_clock``) gets the loop's clock too
  (:meth:`OffPolicy.store_and_learn`).

The episode (:meth:`OffPolicy._rollout`), its metrics, the PRIOR and EVAL rollouts from
the same start, the buffer, ``run_chunk`` and ``train`` are here once, so every option
of the loop and every λ rule means the same for each learner.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable

import jax
import jax.numpy as jnp
from flax import struct

from corerl_jax import fields
from corerl_jax.learners import episode as episode_lib
from corerl_jax.learners import replay
from corerl_jax.learners.rollout import EVAL, PRIOR, TRAIN, batched_like, by_kind, run_kinds
from corerl_jax.mixing import LambdaState, mix, next_episode_lambda, step_lambda
from envs_jax.base import PureEnv

Prior = Callable[[jax.Array], jax.Array]

TRAIN_ON = ("u_rl", "executed")
TIME_LIMITS = ("bootstrap", "terminal")
TRAIN_STARTS = ("batch", "more_than_batch")
CRITIC_ACTION_LAYERS = (2, 1)  # the critic's layer the action enters at (networks.Critic)
LAST_LAYER_INITS = ("small", "default")  # the output layers' init (networks.last_kernel_init)


@struct.dataclass
class StepActions:
    """What one step computes before the env moves (:meth:`OffPolicy.act`): the prior's and
    the learner's actions, the noise state (DDPG's OU; a placeholder for the others), the
    previous step's TD error, the λ mixed with and the adaptive rule's value, and the
    executed ``clip(mix(u_rl, u_prior, lam))``, and the run's λ state after the step (the
    caller puts it back in the run's state as ``lam``)."""

    u_prior: jax.Array
    u_rl: jax.Array
    ou: jax.Array
    td: jax.Array
    lam: jax.Array
    rule: jax.Array
    mixed: jax.Array
    lam_state: LambdaState


def check_section(c, prefix: str, *, positive: tuple[str, ...],
                  non_negative: tuple[str, ...] = ()) -> None:
    """The checks every off-policy section shares (TD3's, SAC's), each a one-line
    :class:`~corerl_jax.fields.ConfigError` naming ``{prefix}.FIELD``: two hidden widths,
    ``positive`` / ``non_negative`` fields (``random_steps`` always the latter), the
    choices ``train_on``, ``time_limit``, ``train_start`` and ``last_layer_init``,
    ``critic_action_layer`` 1 or 2, ``gamma`` in [0, 1], ``tau`` in (0, 1], a batch
    within the buffer."""
    fields.layer_sizes(c.hidden, f"{prefix}.hidden")
    for name in ("buffer_size", "batch_size", *positive):
        fields.positive(getattr(c, name), f"{prefix}.{name}")
    for name in ("random_steps", *non_negative):
        fields.positive(getattr(c, name), f"{prefix}.{name}", allow_zero=True)
    for name, choices in (("train_on", TRAIN_ON), ("time_limit", TIME_LIMITS),
                          ("train_start", TRAIN_STARTS), ("last_layer_init", LAST_LAYER_INITS)):
        fields.choice(getattr(c, name), choices, f"{prefix}.{name}")
    if c.critic_action_layer not in CRITIC_ACTION_LAYERS:
        raise fields.ConfigError(f"{prefix}.critic_action_layer: expected one of"
                                 f" {list(CRITIC_ACTION_LAYERS)}, got {c.critic_action_layer!r}")
    fields.in_unit(c.gamma, f"{prefix}.gamma")
    fields.in_unit(c.tau, f"{prefix}.tau", open_low=True)
    if c.batch_size > c.buffer_size:
        raise fields.ConfigError(f"{prefix}.batch_size ({c.batch_size}) must not exceed"
                                 f" {prefix}.buffer_size ({c.buffer_size})")


def where_tree(pred, new, old):
    """``new`` where ``pred`` (a bool scalar), else ``old``, leaf by leaf (same structure)."""
    return jax.tree.map(lambda n, o: jnp.where(pred, n, o), new, old)


class OffPolicy(episode_lib.EpisodeMetrics):
    """The off-policy loop for one env with static sizes; its methods are pure and
    vmappable. Subclasses set the networks and the pieces the module docstring names."""

    buffer_in_state = True  # the replay buffer is part of the state
    update_metrics: tuple[str, ...] = ("critic_loss", "q_mean")  # what ``learn`` returns

    def __init__(self, env: PureEnv, config, *, eval_every: int = 10, n_probe_states: int = 16):
        """``config`` (the learner's struct) gives the static sizes; the methods take the
        same struct as ``hp``, its traced leaves batched (``[G]``) under a sweep's vmap.
        ``eval_every`` (0: never) and ``n_probe_states`` are how the sweep runs it."""
        self.env = env
        self.config = config
        # a ``learn`` with a ``clock`` parameter gets the loop's clock (TD3's); one written
        # without it (a user's subclass) is called as before
        self.learn_takes_clock = "clock" in inspect.signature(self.learn).parameters
        self.eval_every = eval_every
        self.n_probe_states = n_probe_states  # fixed states where the mixed policy is recorded
        self.low = jnp.asarray(env.action_low, jnp.float32)
        self.high = jnp.asarray(env.action_high, jnp.float32)
        self.metric_names = (*episode_lib.HEAD_METRICS, *self.update_metrics,
                             *episode_lib.tail_metric_names(env))
        self.probe_states, self.probe_obs = episode_lib.probe_points(env, n_probe_states)

    # --- set-up --------------------------------------------------------------------
    def buffer_bytes(self) -> int:
        """Bytes of one run's replay buffer."""
        return replay.nbytes(self.example_transition(), self.config.buffer_size)

    def example_transition(self) -> replay.Transition:
        """A zero one-step :class:`~.replay.Transition` that shapes the buffer.

        ``obs``/``next_obs [O]``, ``u_rl``/``u_prior``/``action [A]``, ``reward``/``terminated []``.
        """
        obs = jnp.zeros(self.env.observation_size, jnp.float32)
        act = jnp.zeros(self.env.action_size, jnp.float32)
        zero = jnp.zeros((), jnp.float32)
        return replay.Transition(obs, act, act, act, zero, obs, zero, zero)

    def empty_buffer(self) -> replay.ReplayBuffer:
        """An empty replay buffer of ``config.buffer_size`` transitions."""
        return replay.init(self.example_transition(), self.config.buffer_size)

    # --- pieces ----------------------------------------------------------------------
    def td_error(self, ts, hp, obs, prev_obs, prev_reward):
        """The previous step's TD error from the TARGET networks (the original's choice):
        ``r_{t-1} + gamma V'(s_t) - V'(s_{t-1})``, ``V'`` the learner's
        :meth:`target_value`; scalar."""
        v = self.target_value(ts, jnp.stack([prev_obs, obs]))
        return prev_reward + hp.gamma * v[1] - v[0]

    def executed_action(self, u_rl, u_prior, lam):
        """``clip(mix(u_rl, u_prior, lam))`` over a batch: ``[B, A], [B, A], [B] -> [B, A]``."""
        return jax.vmap(lambda u, p, l: jnp.clip(mix(u, p, l), self.low, self.high))(
            u_rl, u_prior, lam)

    def networks(self, ts):
        """The parameters whose finiteness the ``diverged`` metric checks."""
        return (ts.actor, ts.critic)

    # --- one training step: the scan below and host loops (corerl_jax.torcs) share it --
    def episode_noise(self, ts):
        """The exploration noise state a training episode starts from (a placeholder
        scalar here; DDPG's OU state)."""
        return jnp.zeros((), jnp.float32)

    def idle_noise(self, ts):
        """The noise state of a PRIOR or EVAL rollout (it explores nothing)."""
        return jnp.zeros_like(self.episode_noise(ts))

    def act(self, ts, hp, prior, obs, prev_obs, prev_r, ou, t, episode, k_noise,
            explore: bool = True, alive=True, kind=None) -> StepActions:
        """One step's actions before the env moves (``explore``, static: with exploration;
        ``alive``: the episode still runs, so the λ rules' states may move).

        ``kind`` (traced, unbatched; the shared PRIOR / EVAL body): in a PRIOR rollout only
        the prior's action is used (its return and statistics), so a real branch skips
        the learner's action, its TD error and the λ rule there, with zeros in their place.
        """
        if kind is not None and not isinstance(kind, int):
            full = functools.partial(self.act, ts, hp, prior, obs, prev_obs, prev_r, ou, t,
                                     episode, k_noise, explore, alive)
            return jax.lax.cond(kind == PRIOR, lambda: self.prior_actions(ts, prior, obs, ou,
                                                                          full), full)
        u_prior = prior(obs)
        u_rl, ou = self.explore_action(ts, hp, obs, ou, k_noise, explore)
        if explore and self.config.random_steps > 0:
            u_rl = self.random_phase_action(ts, u_rl, k_noise)
        td = self.td_error(ts, hp, obs, prev_obs, prev_r)
        lam, rule, lam_state = step_lambda(hp.mixing, ts.lam, td, t, episode, alive,
                                           self.config.mixing.lam_schedule)
        mixed = jnp.clip(mix(u_rl, u_prior, lam), self.low, self.high)
        return StepActions(u_prior, u_rl, ou, td, lam, rule, mixed, lam_state)

    def prior_actions(self, ts, prior, obs, ou, full) -> StepActions:
        """A PRIOR step's :class:`StepActions`: the prior's action executed (clipped), every
        other field zero, or as it came in (``ou``, the λ state), shaped as ``full()``'s."""
        u_prior = prior(obs)
        zeros = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), jax.eval_shape(full))
        return zeros.replace(u_prior=u_prior, u_rl=u_prior, ou=ou, lam_state=ts.lam,
                             mixed=jnp.clip(u_prior, self.low, self.high))

    def random_phase_action(self, ts, u_rl, key):
        """``u_rl``, or during a run's first ``random_steps`` env steps an action uniform
        in the bounds instead, as the TD3 paper's start steps, SB3's
        ``learning_starts`` and rejax's ``fill_buffer``: the buffer's first transitions
        spread over the whole action range, whatever the initial policy does. It is the
        learner's action that is random; the executed one is still its mix with the prior.
        The uniform draw's key is folded from the step's noise key, so the noise stream
        (and every run without a random phase) is unchanged."""
        uniform = jax.random.uniform(jax.random.fold_in(key, 1), u_rl.shape, u_rl.dtype,
                                     jnp.broadcast_to(self.low, u_rl.shape),
                                     jnp.broadcast_to(self.high, u_rl.shape))
        return jnp.where(ts.env_steps < self.config.random_steps, uniform, u_rl)

    def transition(self, obs, a: StepActions, action, reward, next_obs, done, truncation):
        """The stored transition (with its ``lam``) of a step that executed ``action``;
        ``done``/``truncation`` 0./1.: a time-limit end bootstraps unless
        ``time_limit: terminal`` (the original: ``y = r`` there too)."""
        terminated = done if self.config.time_limit == "terminal" else done * (1.0 - truncation)
        return replay.Transition(obs, a.u_rl, a.u_prior, action, reward, next_obs, terminated,
                                 a.lam)

    def store_and_learn(self, ts, hp, prior, tr: replay.Transition, alive, key, clock=None):
        """Add ``tr`` (where ``alive``) and take one gradient step once the buffer holds
        enough (``train_start``): ``(state, *stats, updated)``, ``stats`` in the order of
        ``update_metrics`` (DDPG: ``critic_loss, q_mean``). ``clock``: the loop's env
        steps before this one, the same for every run of a sweep (unbatched; None in a
        host loop of one run), handed to a ``learn`` that has a ``clock`` parameter
        (TD3's ``delay_clock: steps``; a learner written without one needs no change)."""
        st = self.config
        min_size = st.batch_size + (1 if st.train_start == "more_than_batch" else 0)
        ts = ts.replace(buffer=replay.add(ts.buffer, tr, alive),
                        env_steps=ts.env_steps + jnp.asarray(alive).astype(jnp.int32))
        can = alive & (ts.buffer.size >= min_size)
        extra = {"clock": clock} if self.learn_takes_clock else {}
        ts, *stats = self.learn(ts, hp, key, can, prior, **extra)
        return (ts, *stats, can)

    def end_episode(self, ts, hp, ou, rule_mean, episode):
        """After training ``episode``: the next episode's λ (``lam_schedule:
        episode_mean``) from the rule's mean over it."""
        return ts.replace(lam=next_episode_lambda(hp.mixing, ts.lam, rule_mean, episode + 1))

    # --- episodes --------------------------------------------------------------------
    def _rollout(self, ts, hp, prior, x0, keys, episode, kind):
        """One episode from ``x0``: ``(state, accumulators)``.

        ``kind`` is :data:`~corerl_jax.learners.rollout.TRAIN` (a Python int: the learning
        episode, with the exploring action mixed with the prior, each transition stored
        and learned from), or a traced, unbatched ``PRIOR`` or ``EVAL``: the prior alone
        (the paper's baseline, from the same start) or the deterministic mixed action,
        learning nothing. The two non-learning kinds share one traced body (one env step
        in the program for both; the racecar's step is about 70 XLA kernels), and the
        state comes back unchanged from them. Training keeps a body of its own: with
        learning behind a branch on the kind, the cartpole grid ran 1.3× slower.
        """
        env = self.env
        learn = isinstance(kind, int) and kind == TRAIN  # static
        es0 = env.reset_to(x0)
        zero = jnp.zeros((), jnp.float32)
        acc0 = self._acc_init(x0)
        ou0 = self.episode_noise(ts) if learn else self.idle_noise(ts)
        carry0 = batched_like((ts, es0, ou0, es0.obs, zero, jnp.array(True), acc0), x0)

        def step(carry, inputs):
            ts, es, ou, prev_obs, prev_r, alive, acc = carry
            t, key = inputs
            k_noise, k_sample = jax.random.split(key)
            obs = es.obs
            a = self.act(ts, hp, prior, obs, prev_obs, prev_r, ou, t, episode, k_noise,
                         explore=learn, alive=alive, kind=kind)
            ts = ts.replace(lam=a.lam_state)
            u_prior, u_rl, ou, td, lam, rule = a.u_prior, a.u_rl, a.ou, a.td, a.lam, a.rule
            action = by_kind(kind, PRIOR, jnp.clip(u_prior, self.low, self.high), a.mixed)
            es_next = env.step(es, action)
            stats = [zero] * len(self.update_metrics)
            do = zero
            if learn:
                tr = self.transition(obs, a, action, es_next.reward, es_next.obs, es_next.done,
                                     es_next.info["truncation"])
                clock = episode * env.episode_steps + t  # unbatched: shared by the grid
                ts, *stats, can = self.store_and_learn(ts, hp, prior, tr, alive, k_sample,
                                                       clock)
                do = can.astype(jnp.float32)
            acc = {
                "ep": episode_lib.update(
                    acc["ep"], env, alive=alive, t=t, reward=es_next.reward, lam=lam, td=td,
                    lam_max=hp.mixing.lam_max, adaptive=hp.mixing.adaptive, u_rl=u_rl,
                    u_prior=u_prior, low=self.low,
                    high=self.high, state=es.pipeline_state, action=action,
                    next_state=es_next.pipeline_state,
                    region=self.region),
                "upd": {name: acc["upd"][name] + do * v
                        for name, v in zip(self.update_metrics, stats, strict=True)},
                "n_upd": acc["n_upd"] + do,
                "rule": acc["rule"] + alive * (t > 0) * rule,
            }
            alive = alive & (es_next.done == 0)
            return (ts, es_next, ou, obs, es_next.reward, alive, acc), None

        steps = jnp.arange(env.episode_steps)
        (ts, _, ou, *_, acc), _ = jax.lax.scan(step, carry0, (steps, keys))
        if learn:
            rule_mean = acc["rule"] / jnp.maximum(acc["ep"]["n_td"], 1.0)
            ts = self.end_episode(ts, hp, ou, rule_mean, episode)
        return ts, acc

    def _acc_init(self, x0):
        """The accumulators of one episode from ``x0`` (all float32 scalars)."""
        zero = jnp.zeros((), jnp.float32)
        return {"ep": episode_lib.init(self.env, x0, self.region),
                "upd": dict.fromkeys(self.update_metrics, zero),
                "n_upd": zero, "rule": zero}

    def run_episode(self, ts, hp, prior: Prior, episode):
        """Train for one episode; returns the new state and that episode's metrics.

        TRAIN, then through one shared rollout (:meth:`_rollout`) PRIOR from the same
        start and EVAL of the trained policy when ``(episode + 1) % eval_every == 0``.
        ``episode`` is the same for every run of a sweep (unbatched), so the number of
        kinds is a plain loop bound under vmap.
        """
        key, k_reset, k_steps = jax.random.split(ts.key, 3)
        ts = ts.replace(key=key)
        x0 = self.env.sample_initial_state(k_reset)
        keys = jax.random.split(k_steps, self.env.episode_steps)
        ts, acc = self._rollout(ts, hp, prior, x0, keys, episode, TRAIN)
        every = self.eval_every
        due = (episode + 1) % every == 0 if every > 0 else False
        unset = jax.tree.map(lambda a: jnp.full_like(a, jnp.nan), self._acc_init(x0))
        accs = run_kinds(lambda kind: self._rollout(ts, hp, prior, x0, keys, episode, kind)[1],
                         batched_like(unset, x0), (PRIOR, EVAL), last=jnp.where(due, 2, 1))
        acc_prior, acc_eval = accs[PRIOR], accs[EVAL]
        prior_ret, prior_stats = acc_prior["ep"]["ret"], acc_prior["ep"]["stats"]
        eval_ret = acc_eval["ep"]["ret"]  # NaN unless evaluated this episode
        n_upd = jnp.maximum(acc["n_upd"], 1.0)
        no_upd = acc["n_upd"] == 0
        ep = acc["ep"]
        mx = hp.mixing
        lam_probe = jnp.where(mx.adaptive, ep["lam"] / jnp.maximum(ep["n"], 1.0), mx.lam)
        metrics = {
            **episode_lib.finalize(
                ep, prior_return=prior_ret, prior_stats=prior_stats, eval_return=eval_ret,
                is_diverged=episode_lib.diverged(self.networks(ts), ep["ret"]),
                # deterministic mixed action at the probe states after this episode, [P, A]
                # (adaptive: at the episode's mean lambda)
                probe_u_mix=episode_lib.probe_actions(self.policy(ts.actor, self.probe_obs), prior,
                                                  self.probe_obs, lam_probe, self.low,
                                                  self.high)),
            **{name: jnp.where(no_upd, jnp.nan, acc["upd"][name] / n_upd)
               for name in self.update_metrics},
        }
        return ts, metrics

    def run_chunk(self, ts, hp, prior: Prior, episodes, n_episodes):
        """Train over the episode indices ``episodes [C]``, skipping those >= n_episodes.

        ``episodes`` and ``n_episodes`` are shared by all runs (not vmapped), so the
        skip is a real branch; skipped episodes report NaN metrics.
        """

        def body(ts, episode):
            def skip(ts):
                return ts, {k: jnp.full(self.metric_shape(k), jnp.nan, jnp.float32)
                            for k in self.metric_names}

            return jax.lax.cond(
                episode < n_episodes,
                lambda ts: self.run_episode(ts, hp, prior, episode),
                skip,
                ts,
            )

        return jax.lax.scan(body, ts, episodes)

    def train(self, key, hp, prior: Prior, n_episodes: int):
        """A whole run in one call (tests, small experiments): ``(state, metrics [E])``."""
        ts = self.init(key, hp)
        return self.run_chunk(ts, hp, prior, jnp.arange(n_episodes), n_episodes)
