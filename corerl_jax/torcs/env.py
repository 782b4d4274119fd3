"""A host-side, gymnasium-like TORCS env with the JAX racecar's observation and reward.

A policy built for the JAX racecar runs here unchanged. :func:`train_ddpg` is a host loop
over the learner's own per-step functions: the JAX loop is a ``lax.scan`` and cannot wait
for a UDP server.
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

    ``max_seconds``: race time before truncation (150 s, the paper's). ``relaunch``: called
    when the server stops answering (None: raise); then :meth:`reset` relaunches instead of
    sending ``meta 1``, which crashes a console-mode server.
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
        """Start an episode: ``(obs [39], info)``."""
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

        ``info``: ``reason`` (the rule that ended the episode, or ""), ``lap_time``, ``laps``,
        ``best_lap``, ``race_time`` (s), ``stale`` (sensor messages skipped so far).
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
    """Run ``policy(obs) -> action`` for ``episodes``: per-episode ``return``, ``laps``, ...

    ``warmup`` calls the policy once before the server is contacted, so its first (compiling)
    call does not stall the race; leave it off for a policy with state.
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
    """The jitted ``(ts, obs, step, reward, next_obs, done, truncation) -> (ts, critic_loss)``.

    The state is DONATED: otherwise XLA copies the replay buffer every call, and a host
    step must fit in the server's tick. The ``ts`` passed in is invalid afterwards.
    """

    def learn(ts, obs, step, reward, next_obs, done, truncation):
        key, k_sample = jax.random.split(ts.key)
        tr = agent.transition(obs, step, step.mixed, reward, next_obs, done, truncation)
        ts, closs, _, _ = agent.store_and_learn(ts.replace(key=key), hp, prior, tr,
                                                jnp.array(True), k_sample)
        return ts, closs

    return jax.jit(learn, donate_argnums=0)


def make_act_step(agent, hp, prior) -> Callable:
    """The jitted ``(ts, obs, prev_obs, prev_r, ou, t, episode) -> (key, step)`` (no state copy)."""

    def act(ts, obs, prev_obs, prev_r, ou, t, episode):
        key, k_noise = jax.random.split(ts.key)
        return key, agent.act(ts, hp, prior, obs, prev_obs, prev_r, ou, t, episode, k_noise)

    return jax.jit(act)


def _compile_steps(ts, act, learn, agent) -> None:
    """Compile both steps on zeros before the server is contacted (it would not wait)."""
    obs = jnp.zeros(agent.env.obs_size, jnp.float32)
    zero = jnp.float32(0.0)
    _, step = act(ts, obs, obs, zero, agent.episode_noise(ts), 0, 0)
    copy = jax.tree.map(lambda x: jnp.array(x, copy=True), ts)
    jax.block_until_ready(learn(copy, obs, step, zero, obs, zero, zero))


def train_ddpg(env: TorcsEnv, agent, hp, prior, key, episodes: int):
    """Train ``agent`` (a DDPG on the JAX racecar) against the server: ``(state, [dicts])``.

    Each step is the JAX learner's own, so every option means the same here. A CPU step
    exceeds the server's 10 ms: run it in lock-step (``-t``, docs/torcs.md).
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
            ts, ou = ts.replace(key=k, lam=step.lam_state), step.ou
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
