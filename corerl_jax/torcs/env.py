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
step by step against the server (the JAX learner's own loop is a ``lax.scan`` and
cannot wait for a UDP server).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax import replay
from corerl_jax.mixing import mix
from corerl_jax.noise import ou_step
from corerl_jax.torcs import protocol
from corerl_jax.torcs.client import ScrClient, ServerEvent


class TorcsEnv:
    """One car on an SCR server, as a gymnasium-like env.

    Args:
      client: the connection (default ``ScrClient()``: localhost:3001).
      max_steps: steps after which an episode is truncated (150 s at 50 Hz).
      judge_start_steps: the original's grace period of the off-track/progress rules.
      relaunch: called (no arguments) when the server stops answering; None: raise.
      relaunch_tries: relaunches ``reset`` tries before giving up.
    """

    def __init__(self, client: ScrClient | None = None, max_steps: int = 7500,
                 judge_start_steps: int = 100, relaunch: Callable[[], None] | None = None,
                 relaunch_tries: int = 2):
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"TorcsEnv: max_steps must be an integer >= 1, got {max_steps!r}")
        self.client = client if client is not None else ScrClient()
        self.max_steps = max_steps
        self.judge_start_steps = judge_start_steps
        self.relaunch = relaunch
        self.relaunch_tries = relaunch_tries
        self.window = protocol.Window()
        self.steps = 0
        self._obs29 = None
        self._sensors: dict = {}
        self._damage = 0.0
        self.lap_time = math.nan

    def _start_episode(self) -> dict:
        if self.client.identified:
            self.client.request_restart()  # meta 1, as the original's reset
        self.client.identify()
        while True:
            msg = self.client.receive()
            if isinstance(msg, dict):
                return msg
            if msg is ServerEvent.SHUTDOWN:
                raise ConnectionError("SCR server shut down at the start of an episode")
            self.client.identify()  # restarted meanwhile

    def reset(self):
        """Start an episode: ``(obs [39], info)``."""
        for attempt in range(self.relaunch_tries + 1):
            try:
                sensors = self._start_episode()
                break
            except TimeoutError:
                if self.relaunch is None or attempt == self.relaunch_tries:
                    raise
                self.client.close()
                self.relaunch()
        self.steps = 0
        self.lap_time = math.nan
        self._sensors = sensors
        self._damage = float(sensors.get("damage", 0.0))
        self._obs29 = protocol.original_observation(sensors)
        self.window.reset(self._obs29)
        return self.window.observation(self._obs29), {"sensors": sensors}

    def step(self, u):
        """Apply ``u = [steer, accel, brake]`` for one tick."""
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
            return obs, 0.0, False, True, {"relaunched": True, "lap_time": self.lap_time}
        if isinstance(msg, ServerEvent):
            obs = self.window.observation(self._obs29)
            done = msg is ServerEvent.SHUTDOWN
            return obs, 0.0, done, not done, {"event": msg.value, "lap_time": self.lap_time}
        self.window.push(self._obs29)  # the observation just acted on joins the window
        reward, terminated, reason = protocol.reward_and_termination(
            msg, self._damage, self.steps, self.judge_start_steps)
        self.steps += 1
        self._sensors, self._damage = msg, float(msg.get("damage", self._damage))
        last_lap = float(msg.get("lastLapTime", 0.0))
        if math.isnan(self.lap_time) and last_lap > 0:
            self.lap_time = last_lap
        self._obs29 = protocol.original_observation(msg)
        truncated = self.steps >= self.max_steps and not terminated
        info = {"reason": reason, "lap_time": self.lap_time, "sensors": msg}
        return self.window.observation(self._obs29), reward, terminated, truncated, info

    def close(self) -> None:
        """Close the client's socket (the server keeps running)."""
        self.client.close()


def evaluate(env: TorcsEnv, policy: Callable, episodes: int = 1) -> list[dict]:
    """Run ``policy(obs) -> action`` for ``episodes``; per episode: return, steps, lap time."""
    out = []
    for _ in range(episodes):
        obs, _ = env.reset()
        ret, steps, info = 0.0, 0, {}
        while True:
            obs, r, terminated, truncated, info = env.step(np.asarray(policy(obs)))
            ret, steps = ret + r, steps + 1
            if terminated or truncated:
                break
        out.append({"return": ret, "steps": steps, "lap_time": info.get("lap_time", math.nan),
                    "reason": info.get("reason", info.get("event", "time_limit"))})
    return out


def mixed_policy(agent, actor_params, prior, lam: float) -> Callable:
    """The deterministic CORE-RL policy ``clip(u_rl/(1+lam) + lam/(1+lam) u_prior)``."""

    @jax.jit
    def act(obs):
        u = mix(agent.policy(actor_params, obs), prior(obs), jnp.float32(lam))
        return jnp.clip(u, agent.low, agent.high)

    return lambda obs: np.asarray(act(jnp.asarray(obs, jnp.float32)))


def train_ddpg(env: TorcsEnv, agent, hp, prior, key, episodes: int):
    """Train ``agent`` (a :class:`corerl_jax.learners.ddpg.DDPG` built on the JAX racecar,
    which has the same sizes) against the server, one jitted call per step.

    Same algorithm as the JAX learner: OU noise, lambda fixed or adaptive
    (``agent.mixing_weight``), the buffer stores u_rl and u_prior, one gradient step per
    environment step. Returns ``(state, [per-episode dicts])``.
    """
    ts = agent.init(key, hp)

    @jax.jit
    def act(ts, obs, prev_obs, prev_r, ou, t, episode):
        key, k_noise = jax.random.split(ts.key)
        ou = ou_step(ou, k_noise, hp.noise_sigma, hp.noise_theta, hp.noise_dt)
        u_rl = agent.policy(ts.actor, obs) + ou
        u_prior = prior(obs)
        lam = agent.mixing_weight(ts, hp, obs, prev_obs, prev_r, t, episode)
        action = jnp.clip(mix(u_rl, u_prior, lam), agent.low, agent.high)
        return ts.replace(key=key), action, u_rl, u_prior, ou, lam

    @jax.jit
    def learn(ts, tr):
        key, k_sample = jax.random.split(ts.key)
        ts = ts.replace(key=key, buffer=replay.add(ts.buffer, tr), env_steps=ts.env_steps + 1)
        ts, closs, _ = agent.learn(ts, hp, k_sample, ts.buffer.size >= agent.static.batch_size)
        return ts, closs

    history = []
    for episode in range(episodes):
        obs, _ = env.reset()
        obs = jnp.asarray(obs)
        prev_obs, prev_r = obs, jnp.float32(0.0)
        ou = jnp.zeros(agent.env.action_size, jnp.float32)
        ret, lam_sum, t, info = 0.0, 0.0, 0, {}
        while True:
            ts, action, u_rl, u_prior, ou, lam = act(ts, obs, prev_obs, prev_r, ou, t, episode)
            nxt, r, terminated, truncated, info = env.step(np.asarray(action))
            nxt = jnp.asarray(nxt)
            tr = replay.Transition(obs, u_rl, u_prior, action, jnp.float32(r), nxt,
                                   jnp.float32(terminated))
            ts, _ = learn(ts, tr)
            ret, lam_sum, t = ret + r, lam_sum + float(lam), t + 1
            prev_obs, prev_r, obs = obs, jnp.float32(r), nxt
            if terminated or truncated:
                break
        history.append({"episode": episode, "return": ret, "steps": t,
                        "lam_mean": lam_sum / t, "lap_time": info.get("lap_time", math.nan)})
    return ts, history
