"""A brax ``Env`` assembled from an environment module's pure functions.

brax's interface (``reset(rng) -> State``, ``step(state, action) -> State``) is what the
learners and brax's own trainers call. The physics lives in module-level pure functions
(``dynamics(params, x, u)``, ``reward``, ...) and the constants in a ``Params`` pytree, so
an env object is a thin, cheap view: ``type(env)(params=p)`` inside a vmapped function
gives an env per parameter set.

``State.pipeline_state`` is the physical state vector (``[state_size]``; the observation
``[obs_size]`` is ``observe(x)``, equal to ``x`` unless a subclass says otherwise);
``State.info`` holds ``episode_step``
(int32, steps taken in the episode) and ``truncation`` (1.0 when the time limit ended
the episode). The counter is deliberately NOT brax's ``steps`` key: brax's
``EpisodeWrapper`` adds to ``info["steps"]`` itself, and sharing it would count every
step twice (episodes cut at half their length under brax's trainers). It restarts at 0
on the step that ends an episode, so that brax's ``AutoResetWrapper`` (which resets only
the state, the observation and ``steps``) starts the next episode from a zero count.
``done = max(terminated, truncation)``, brax's convention, so brax's
``termination = done * (1 - truncation)`` is 0 for a pure time-limit end.
"""

from __future__ import annotations

import abc
import copy
import dataclasses
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
from flax import struct

# the CPU-only compile-time workarounds, importable from here as the envs always did
from envs_jax.xla_cpu import computed_once, normal_once  # noqa: F401


@struct.dataclass
class State:
    """brax's ``envs.base.State``, field for field, without importing brax (and MuJoCo).

    brax's wrappers and trainers read these fields by name, so they run our envs as theirs;
    importing brax takes seconds that a cartpole sweep need not wait for.
    """

    pipeline_state: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict = struct.field(default_factory=dict)
    info: dict = struct.field(default_factory=dict)


class Env(abc.ABC):
    """brax's ``envs.base.Env`` interface (``envs_jax.register_with_brax`` makes every
    :class:`PureEnv` one of brax's too, ``isinstance`` included)."""

    @abc.abstractmethod
    def reset(self, rng: jax.Array) -> State:
        """A fresh episode."""

    @abc.abstractmethod
    def step(self, state: State, action: jax.Array) -> State:
        """One step of the dynamics."""

    @property
    def unwrapped(self) -> Env:
        """brax: the env under any wrappers, here itself."""
        return self



class PureEnv(Env):
    """Base class: subclasses set the class attributes and implement the hooks."""

    name: str = ""
    obs_size: int = 0
    act_size: int = 0
    episode_steps: int = 0
    state_size: int = 0  # 0: the physical state is the observation (obs_size)
    # Per-step statistics the learners reduce over an episode, name -> "sum" | "min" |
    # "max"; ``step_stats`` returns one scalar per name. Reported for the mixed policy
    # as ``<name>`` and for the prior alone (same start) as ``prior_<name>``.
    step_stat_reductions: ClassVar[dict[str, str]] = {}
    # Fields of ``params`` that hold data (recorded episodes, a lookup table) rather than
    # constants. The sweep passes them to its compiled programs as inputs instead of
    # baking them in as literals: megabytes of literal slow XLA's compile and bloat its
    # cached programs, while a gather from an input gives the same values.
    data_fields: ClassVar[tuple[str, ...]] = ()

    def __init__(self, params):
        self.params = params

    def data(self) -> dict[str, jax.Array]:
        """The :attr:`data_fields` of ``params`` by name (empty for most envs)."""
        return {name: getattr(self.params, name) for name in self.data_fields}

    def with_data(self, data: dict[str, jax.Array]) -> PureEnv:
        """A shallow copy of this env whose data fields are ``data`` (e.g. tracers).

        What a program does with it is what it does with this env, the data read as
        inputs rather than constants.
        """
        if set(data) != set(self.data_fields):
            raise ValueError(f"{self.name}: with_data expects the fields"
                             f" {list(self.data_fields)}, got {sorted(data)}")
        env = copy.copy(self)
        env.params = dataclasses.replace(self.params, **data)
        return env

    # --- hooks -------------------------------------------------------------------
    def sample_initial_state(self, key: jax.Array) -> jax.Array:
        """Hook: a random initial physical state, ``key -> x0 [physical_state_size]``.

        Called by :meth:`reset` and by the learners at every episode start and for their probe
        states (vmapped over keys): must be pure and jittable, float32.
        """
        raise NotImplementedError

    def next_state(self, x: jax.Array, u: jax.Array) -> jax.Array:
        """Hook: the dynamics, ``x [physical_state_size], u [act_size] -> x_next``.

        Called by :meth:`step` once per step (0.02 s for the cartpole and the racecar, 0.1 s
        for car following); should saturate ``u`` to the bounds itself (the learners also clip
        the executed action). Pure, no key: any noise must be a function of ``x``.
        """
        raise NotImplementedError

    def reward(self, x: jax.Array, u: jax.Array, x_next: jax.Array) -> jax.Array:
        """Hook: the reward of the transition ``x -> x_next`` under ``u`` (float scalar ``[]``).

        Called by :meth:`step` after :meth:`next_state`.
        """
        raise NotImplementedError

    def observe(self, x: jax.Array) -> jax.Array:
        """Hook: what the agent sees, ``x [physical_state_size] -> obs [obs_size]``.

        Default: the state itself. Called by :meth:`reset_to` and :meth:`step`.
        """
        return x

    def terminated(self, x_next: jax.Array) -> jax.Array:
        """Hook: 1.0 if ``x_next`` is terminal (no bootstrap through it), else 0.0; ``[]``.

        Called by :meth:`step`. Default: never (only the time limit ends an episode).
        """
        return jnp.zeros((), jnp.float32)

    def deviation_metrics(self, x: jax.Array) -> dict[str, jax.Array]:
        """Per-step deviations from the equilibrium; learners report episode maxima."""
        return {}

    def step_stats(self, x: jax.Array, u: jax.Array, x_next: jax.Array) -> dict[str, jax.Array]:
        """Scalars per step, keyed as ``step_stat_reductions`` (e.g. collisions, fuel)."""
        return {}

    @property
    def action_low(self) -> jax.Array:
        """Lower action bounds ``[act_size]``: the learners clip the executed action to them."""
        raise NotImplementedError

    @property
    def action_high(self) -> jax.Array:
        """Upper action bounds ``[act_size]`` (see :attr:`action_low`)."""
        raise NotImplementedError

    @property
    def physical_state_size(self) -> int:
        """Length of ``pipeline_state`` (the observation's length unless set apart)."""
        return self.state_size or self.obs_size

    # --- brax Env interface ------------------------------------------------------
    @property
    def observation_size(self) -> int:
        """brax: the observation's length, ``obs_size``."""
        return self.obs_size

    @property
    def action_size(self) -> int:
        """brax: the action's length, ``act_size``."""
        return self.act_size

    @property
    def backend(self) -> str:
        """brax: the physics backend's name; ``"jax"`` (pure JAX functions, no pipeline)."""
        return "jax"

    def reset(self, rng: jax.Array) -> State:
        """A fresh episode from the initial-state distribution."""
        return self.reset_to(self.sample_initial_state(rng))

    def reset_to(self, x0: jax.Array) -> State:
        """A fresh episode from a given physical state ``x0`` (``[physical_state_size]``)."""
        x0 = jnp.asarray(x0, jnp.float32)
        n = self.physical_state_size
        if x0.shape != (n,):
            raise ValueError(f"{self.name}: initial state must have shape ({n},), got {x0.shape}")
        zero = jnp.zeros((), jnp.float32)
        return State(
            pipeline_state=x0,
            obs=self.observe(x0),
            reward=zero,
            done=zero,
            metrics={},
            info={"episode_step": jnp.zeros((), jnp.int32), "truncation": zero},
        )

    def step(self, state: State, action: jax.Array) -> State:
        """Advance one step; the action is saturated to the bounds by the dynamics."""
        action = self.checked_action(action)
        x = state.pipeline_state
        x_next = self.next_state(x, action)
        return self.advanced(state, x_next, self.observe(x_next),
                             self.reward(x, action, x_next).astype(jnp.float32),
                             self.terminated(x_next))

    def checked_action(self, action) -> jax.Array:
        """``action`` as an array of shape ``[act_size]`` (``ValueError`` otherwise)."""
        action = jnp.asarray(action)
        if action.shape != (self.act_size,):
            raise ValueError(
                f"{self.name}: action must have shape ({self.act_size},), got {action.shape}"
            )
        return action

    def advanced(self, state: State, x_next, obs, reward, terminated) -> State:
        """``state`` one step on: the time limit is a truncation at ``episode_steps`` (no
        bootstrap is cut), ``done`` either, and the step count restarts after it. Every
        env's ``step`` ends here, its own dynamics, reward and termination given."""
        steps = state.info["episode_step"] + 1
        truncation = (steps >= self.episode_steps).astype(jnp.float32)
        done = jnp.maximum(terminated, truncation)
        return state.replace(
            pipeline_state=x_next, obs=obs, reward=reward, done=done,
            # keep any keys wrappers added (brax's wrappers rely on it)
            info={**state.info, "episode_step": jnp.where(done > 0, 0, steps),
                  "truncation": truncation * (1.0 - terminated)},
        )
