"""A host-side, gymnasium-like TORCS env with the JAX racecar's observation and reward.

``TorcsEnv.reset() -> (obs [39], info)`` and ``step(u [3]) -> (obs, reward, terminated,
truncated, info)``. The observation is :mod:`envs_jax.racecar`'s (the original's 29
values, then the PID prior's window), so a policy or prior built for the JAX racecar
runs here unchanged. Gears are chosen by speed (50/80/110/140/170 km/h) as in the
original's client; the clutch is left to TORCS' automatic clutch.

A server that stops answering raises :class:`TimeoutError`, unless a relaunch hook is
given (e.g. a :class:`~corerl_jax.torcs.launcher.ServerLauncher`): then ``reset``
relaunches and retries, and ``step`` relaunches and ends the episode as truncated with
``info["relaunched"] = True``.

:func:`evaluate` runs a policy (any callable ``obs -> action``, e.g.
:func:`mixed_policy`) for some episodes; :func:`train_ddpg` trains the project's DDPG
step by step against the server: the JAX learner's loop is a ``lax.scan`` and cannot wait
for a UDP server, so the host loop calls the same per-step functions the scan does.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.mixing import mix
from corerl_jax.torcs import protocol
from corerl_jax.torcs.client import ScrClient, ServerEvent
from envs_jax import racecar


class TorcsEnv:
    """One car on an SCR server, as a gymnasium-like env.

    Args:
      client: the connection (default ``ScrClient()``: localhost:3001).
      max_seconds: race time (the server's clock, from the start signal) after which an
        episode is truncated; 150 s, the paper's time-out. The server's control ticks
        alternate 20 and 22 ms, so this is about 7100 steps, not 7500.
      max_steps: if given, also truncate after that many steps.
      judge_start_steps: the original's grace period of the off-track/progress rules.
      relaunch: called (no arguments) when the server stops answering; None: raise.
        With a relaunch hook, :meth:`reset` also starts each later episode by
        relaunching instead of sending ``meta 1`` (which crashes a console-mode server).
      relaunch_tries: relaunches ``reset`` tries before giving up.
      skip_start_hold: let the server's start hold (the ticks before the start signal,
        ``curLapTime < 0``, about 1 s) pass with a neutral action inside :meth:`reset`,
        so that step 0 is the start, as in the JAX racecar.
    """

    def __init__(self, client: ScrClient | None = None, max_seconds: float = 150.0,
                 max_steps: int | None = None, judge_start_steps: int = 100,
                 relaunch: Callable[[], None] | None = None, relaunch_tries: int = 2,
                 skip_start_hold: bool = True):
        if max_steps is not None and not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"TorcsEnv: max_steps must be an integer >= 1, got {max_steps!r}")
        if not (isinstance(max_seconds, int | float) and max_seconds > 0):
            raise ValueError(f"TorcsEnv: max_seconds must be a number > 0, got {max_seconds!r}")
        self.client = client if client is not None else ScrClient()
        self.max_seconds = float(max_seconds)
        self.max_steps = max_steps
        self.judge_start_steps = judge_start_steps
        self.relaunch = relaunch
        self.relaunch_tries = relaunch_tries
        self.skip_start_hold = skip_start_hold
        self.window = protocol.Window()
        self.steps = 0
        self.hold_steps = 0
        self._obs29 = None
        self._sensors: dict = {}
        self._damage = 0.0
        self.laps = protocol.LapClock()

    def _first_sensors(self) -> dict:
        while True:
            msg = self.client.receive()
            if isinstance(msg, dict):
                return msg
            if msg is ServerEvent.SHUTDOWN:
                raise ConnectionError("SCR server shut down at the start of an episode")
            self.client.identify()  # restarted meanwhile

    def _start_episode(self) -> dict:
        if self.client.identified:
            if self.relaunch is not None:
                # a fresh server instead of meta 1: in console mode (torcs -r) the server
                # crashes on meta 1, and a restarted race leaks memory anyway
                self.client.close()
                self.relaunch()
            else:
                self.client.request_restart()  # meta 1, as the original's reset
        self.client.identify()
        sensors = self._first_sensors()
        self.hold_steps = 0
        while self.skip_start_hold and protocol.in_start_hold(sensors):
            self.client.send_action(protocol.torcs_action(protocol.NEUTRAL_ACTION, 0.0))
            sensors = self._first_sensors()
            self.hold_steps += 1
        return sensors

    def reset(self):
        """Start an episode: ``(obs [39], info)``; ``info["hold_steps"]``: start-hold ticks."""
        for attempt in range(self.relaunch_tries + 1):
            try:
                sensors = self._start_episode()
                break
            except TimeoutError as e:
                if self.relaunch is None:
                    raise
                if attempt == self.relaunch_tries:
                    # what the launcher knows (running? its stderr) beside the timeout
                    status = getattr(self.relaunch, "status", None)
                    raise TimeoutError(f"{e}; {status()}" if callable(status) else str(e)
                                       ) from None
                self.client.close()
                self.relaunch()
        self.steps = 0
        self.laps = protocol.LapClock()
        self.laps.update(sensors)
        self._sensors = sensors
        self._damage = float(sensors.get("damage", 0.0))
        self._obs29 = protocol.original_observation(sensors)
        self.window.reset(self._obs29)
        return self.window.observation(self._obs29), {"sensors": sensors,
                                                      "hold_steps": self.hold_steps}

    def _lap_info(self) -> dict:
        return {"lap_time": self.laps.first, "laps": list(self.laps.laps),
                "best_lap": self.laps.best, "race_time": self.laps.race_time,
                "stale": self.client.stale}

    def step(self, u):
        """Apply ``u = [steer, accel, brake]`` for one tick.

        ``info``: ``reason`` (which rule ended the episode, or ""), ``lap_time`` (TORCS'
        first lap, which starts on the grid behind the line), ``laps`` (every completed
        lap, s), ``best_lap``, ``race_time`` (s since the start signal), ``stale`` (sensor
        messages skipped so far: the server ran ticks without an answer).
        """
        if self._obs29 is None:
            raise RuntimeError("TorcsEnv.step: reset() first")
        speed = float(self._sensors.get("speedX", 0.0))
        try:
            self.client.send_action(protocol.torcs_action(u, speed))
            msg = self.client.receive()
        except TimeoutError:
            if self.relaunch is None:
                raise
            self.client.close()
            self.relaunch()
            obs = self.window.observation(self._obs29)
            return obs, 0.0, False, True, {"relaunched": True, **self._lap_info()}
        if isinstance(msg, ServerEvent):
            obs = self.window.observation(self._obs29)
            done = msg is ServerEvent.SHUTDOWN
            return obs, 0.0, done, not done, {"event": msg.value, **self._lap_info()}
        self.window.push(self._obs29)  # the observation just acted on joins the window
        reward, terminated, reason = protocol.reward_and_termination(
            msg, self._damage, self.steps, self.judge_start_steps)
        self.steps += 1
        self._sensors, self._damage = msg, float(msg.get("damage", self._damage))
        self.laps.update(msg)
        self._obs29 = protocol.original_observation(msg)
        out_of_time = self.laps.race_time >= self.max_seconds or (
            self.max_steps is not None and self.steps >= self.max_steps)
        truncated = out_of_time and not terminated
        info = {"reason": reason, "sensors": msg, **self._lap_info()}
        return self.window.observation(self._obs29), reward, terminated, truncated, info

    def close(self) -> None:
        """Close the client's socket (the server keeps running)."""
        self.client.close()


def evaluate(env: TorcsEnv, policy: Callable, episodes: int = 1,
             warmup: bool = True) -> list[dict]:
    """Run ``policy(obs) -> action`` for ``episodes``.

    Per episode: ``return``, ``steps``, ``reason``, ``lap_time`` (the first lap, from
    the grid), ``laps`` (every completed lap), ``best_lap`` and ``stale`` (sensor
    messages the client skipped in that episode; 0 in lock-step). ``warmup`` calls the
    policy once on a zero observation before the server is contacted, so that its first
    call (JAX compiling or dispatching for the first time: up to seconds) does not stall
    the race; leave it off for a policy that keeps state between calls.
    """
    if warmup:
        np.asarray(policy(np.zeros(racecar.OBS_SIZE, np.float32)))
    out = []
    for _ in range(episodes):
        stale0 = env.client.stale
        obs, _ = env.reset()
        ret, steps, info = 0.0, 0, {}
        while True:
            obs, r, terminated, truncated, info = env.step(np.asarray(policy(obs)))
            ret, steps = ret + r, steps + 1
            if terminated or truncated:
                break
        out.append({"return": ret, "steps": steps, **_episode_laps(info),
                    "stale": env.client.stale - stale0,
                    "reason": info.get("reason") or info.get("event", "time_limit")})
    return out


def _episode_laps(info: dict) -> dict:
    return {"lap_time": info.get("lap_time", math.nan), "laps": info.get("laps", []),
            "best_lap": info.get("best_lap", math.nan)}


def mixed_policy(agent, actor_params, prior, lam: float) -> Callable:
    """The deterministic CORE-RL policy ``clip(u_rl/(1+lam) + lam/(1+lam) u_prior)``."""

    @jax.jit
    def act(obs):
        u = mix(agent.policy(actor_params, obs), prior(obs), jnp.float32(lam))
        return jnp.clip(u, agent.low, agent.high)

    return lambda obs: np.asarray(act(jnp.asarray(obs, jnp.float32)))


def make_learn_step(agent, hp, prior) -> Callable:
    """The jitted ``(ts, obs, step, reward, next_obs, done, truncation) -> (ts,
    critic_loss)`` of :func:`train_ddpg`: the learner's own
    :meth:`~corerl_jax.learners.ddpg.DDPG.transition` and
    :meth:`~corerl_jax.learners.ddpg.DDPG.store_and_learn`, so the stored transition holds
    the executed action and its λ (``train_on: executed`` learns from them).

    The state is DONATED (``donate_argnums=0``): without that XLA copies the whole replay
    buffer on every call, several times the cost of the step itself, and a host step must
    fit in the server's 10 ms. The ``ts`` passed in is invalid afterwards.
    """

    def learn(ts, obs, step, reward, next_obs, done, truncation):
        key, k_sample = jax.random.split(ts.key)
        tr = agent.transition(obs, step, step.mixed, reward, next_obs, done, truncation)
        ts, closs, _, _ = agent.store_and_learn(ts.replace(key=key), hp, prior, tr,
                                                jnp.array(True), k_sample)
        return ts, closs

    return jax.jit(learn, donate_argnums=0)


def make_act_step(agent, hp, prior) -> Callable:
    """The jitted ``(ts, obs, prev_obs, prev_r, ou, t, episode) -> (key, step)`` of
    :func:`train_ddpg`: the learner's own :meth:`~corerl_jax.learners.ddpg.DDPG.act`
    (``step.mixed`` is the action to execute, ``step.lam`` its λ).

    It returns the new PRNG key, not a new state: a state among the outputs would be a
    copy of the replay buffer (the state is read here, not donated).
    """

    def act(ts, obs, prev_obs, prev_r, ou, t, episode):
        key, k_noise = jax.random.split(ts.key)
        return key, agent.act(ts, hp, prior, obs, prev_obs, prev_r, ou, t, episode, k_noise)

    return jax.jit(act)


def _compile_steps(ts, act, learn, agent) -> None:
    """Run both jitted steps once on zeros (``learn`` on a throwaway copy of the state),
    so that they are compiled before the server is contacted: compiling takes seconds,
    during which a server not in lock-step drives the car on its last action."""
    obs = jnp.zeros(agent.env.obs_size, jnp.float32)
    zero = jnp.float32(0.0)
    _, step = act(ts, obs, obs, zero, agent.episode_noise(ts), 0, 0)
    copy = jax.tree.map(lambda x: jnp.array(x, copy=True), ts)
    jax.block_until_ready(learn(copy, obs, step, zero, obs, zero, zero))


def train_ddpg(env: TorcsEnv, agent, hp, prior, key, episodes: int):
    """Train ``agent`` (a :class:`corerl_jax.learners.ddpg.DDPG` built on the JAX racecar,
    which has the same sizes) against the server, two jitted calls per step.

    Each step is the JAX learner's own (:meth:`~corerl_jax.learners.ddpg.DDPG.act`,
    ``transition``, ``store_and_learn``; ``end_episode`` after each episode), so every
    option of the ``ddpg:`` and ``mixing:`` sections means the same here: OU noise, λ
    fixed or adaptive (per step, or ``lam_schedule: episode_mean``), ``train_on``,
    ``time_limit``, ``noise_reset``, ``train_start``. Both jitted functions are compiled
    before the first episode. A step still takes milliseconds to tens of milliseconds on
    a CPU, more than the server's default 10 ms: run the server in lock-step (``-t``, see
    docs/torcs.md). Returns ``(state, [per-episode dicts])``; ``lam_mean`` is the mean λ
    an episode mixed with.
    """
    # own buffers for every leaf: the initial state shares some (target nets = nets),
    # and a donated argument may not hold the same buffer twice
    ts = jax.tree.map(lambda x: jnp.array(x, copy=True), agent.init(key, hp))
    act = make_act_step(agent, hp, prior)
    learn = make_learn_step(agent, hp, prior)
    _compile_steps(ts, act, learn, agent)
    history = []
    for episode in range(episodes):
        stale0 = env.client.stale
        obs, _ = env.reset()
        obs = jnp.asarray(obs)
        prev_obs, prev_r = obs, jnp.float32(0.0)
        ou = agent.episode_noise(ts)
        ret, lam_sum, rule_sum, t, info = 0.0, 0.0, 0.0, 0, {}
        while True:
            k, step = act(ts, obs, prev_obs, prev_r, ou, t, episode)
            ts, ou = ts.replace(key=k), step.ou
            nxt, r, terminated, truncated, info = env.step(np.asarray(step.mixed))
            nxt = jnp.asarray(nxt)
            ts, _ = learn(ts, obs, step, jnp.float32(r), nxt,
                          jnp.float32(terminated or truncated), jnp.float32(truncated))
            # the rule's mean over the steps with a previous one (t > 0), as the scan's
            rule_sum += float(step.rule) if t > 0 else 0.0
            ret, lam_sum, t = ret + r, lam_sum + float(step.lam), t + 1
            prev_obs, prev_r, obs = obs, jnp.float32(r), nxt
            if terminated or truncated:
                break
        ts = agent.end_episode(ts, hp, ou, jnp.float32(rule_sum / max(t - 1, 1)), episode)
        history.append({"episode": episode, "return": ret, "steps": t,
                        "lam_mean": lam_sum / t, **_episode_laps(info),
                        "stale": env.client.stale - stale0,
                        "reason": info.get("reason") or info.get("event", "time_limit")})
    return ts, history
