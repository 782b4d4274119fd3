"""Any brax ``Env`` (a ``PipelineEnv``) as a :class:`~envs_jax.base.PureEnv`: a CORE-RL task.

The physical state is the vector ``x = [q, qd]`` (``[q_size + qd_size]``) of the brax
system's generalized coordinates and velocities. Each step rebuilds brax's pipeline state
from it (``pipeline_init(q, qd)``, which computes kinematics, mass matrix and constraint
Jacobians from ``q, qd`` alone) and calls the brax env's OWN ``step``: its reward and its
``done`` are kept exactly, and brax's done is the termination (``terminated``, no
bootstrap). The time limit is this env's ``episode_steps`` (default 1000, the
``episode_length`` brax trains its tasks with), a truncation as everywhere in this project.
The initial distribution is brax's ``reset`` (its ``pipeline_state``'s ``q, qd``), and the
action is brax's, in ``[-1, 1]`` per actuator.

Why ``[q, qd]`` and not brax's whole pipeline state: the learners store physical states
(probe states, replay), a prior is synthesized by linearizing ``x -> x_next`` (a Jacobian
in the system's real coordinates), and ``pipeline_init`` is a function of ``q, qd`` only.
The one difference from brax's own rollout: brax refines the inverse mass matrix from the
previous step's (``matrix_inv_iterations``), here it is computed exactly every step; a
closed-loop rollout agrees with brax's to float32 rounding (tests/test_brax_adapter.py).

``params`` is the brax ``System`` pytree (masses, inertias, link offsets, gear, time step),
so ``type(env)(params=sys2)`` is the same task on another physical system;
:func:`scale_physics` builds the crude model a prior is designed on. Only the
``generalized`` pipeline is tested (``positional`` and ``spring`` may work; ``mjx`` keeps
its model elsewhere than ``sys.link``).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import functools
import io
from collections.abc import Callable
from typing import ClassVar

import jax
import jax.numpy as jnp

from envs_jax.base import PureEnv

with contextlib.redirect_stdout(io.StringIO()):  # mujoco prints about optional 'warp'
    from brax import base as brax_base
    from brax import envs as brax_envs
    from brax.envs.base import State as BraxState

DEFAULT_EPISODE_STEPS = 1000  # brax's training episode_length for its tasks
BACKENDS = ("generalized", "positional", "spring")


@dataclasses.dataclass(frozen=True)
class Task:
    """What this project needs of a brax task beyond brax's ``step``.

    ``terminated(env, pipeline_state) -> []`` repeats brax's ``done`` as a function of the
    state alone (the :meth:`PureEnv.terminated` hook; ``step`` uses brax's own done);
    ``deviations(env, x) -> {name: []}`` are the per-step deviations whose episode maxima
    are reported (``max_<name>`` columns).
    """

    terminated: Callable | None = None
    deviations: Callable | None = None


def _tip_height(ps) -> jax.Array:
    """Height of the second pole's tip, as brax's inverted_double_pendulum computes it."""
    tip = ps.x.take(2).do(brax_base.Transform.create(pos=jnp.array([0.0, 0.0, 0.6])))
    return tip.pos[2]


TASKS: dict[str, Task] = {
    # brax: done = |obs[1]| > 0.2, obs = [q, qd]
    "inverted_pendulum": Task(
        terminated=lambda env, ps: (jnp.abs(ps.q[1]) > 0.2).astype(jnp.float32),
        deviations=lambda env, x: {"abs_angle": jnp.abs(x[1]), "abs_x": jnp.abs(x[0]),
                                   "state_norm": jnp.linalg.norm(x)}),
    # brax: done = y_tip <= 1 (upright: 1.2)
    "inverted_double_pendulum": Task(
        terminated=lambda env, ps: (_tip_height(ps) <= 1.0).astype(jnp.float32),
        deviations=lambda env, x: {"abs_angle": jnp.max(jnp.abs(x[1:3])),
                                   "abs_x": jnp.abs(x[0]), "state_norm": jnp.linalg.norm(x)}),
}


@functools.cache
def load_brax_env(name: str, backend: str = "generalized"):
    """brax's env ``name`` on ``backend`` (loaded once per process: parsing MJCF is slow)."""
    if backend not in BACKENDS:
        raise ValueError(f"brax: backend must be one of {list(BACKENDS)}, got {backend!r}")
    if name not in brax_envs._envs:
        raise ValueError(f"brax: unknown env {name!r}; expected one of"
                         f" {sorted(brax_envs._envs)}")
    with contextlib.redirect_stdout(io.StringIO()):
        env = brax_envs.get_environment(name, backend=backend)
    if not hasattr(env, "sys") or not hasattr(env, "pipeline_init"):
        raise ValueError(f"brax: env {name!r} is not a PipelineEnv (no sys / pipeline_init)")
    return env


@functools.cache
def _templates(name: str, backend: str):
    """Shapes of brax's obs, metrics and info of ``name`` (from an abstract reset)."""
    env = load_brax_env(name, backend)
    return jax.eval_shape(env.reset, jax.ShapeDtypeStruct((2,), jnp.uint32))


class BraxEnv(PureEnv):
    """A brax task as a ``PureEnv``: ``BraxEnv(env="hopper", episode_steps=1000)``.

    Keyword options: ``env`` (brax's name), ``backend`` (default ``generalized``),
    ``episode_steps`` (time limit), ``params`` (a brax ``System``: the simulated physics,
    default brax's own). Subclasses fix ``brax_name`` (:class:`InvertedPendulum`,
    :class:`InvertedDoublePendulum`).
    """

    brax_name: ClassVar[str] = ""

    def __init__(self, params=None, *, env: str | None = None, backend: str = "generalized",
                 episode_steps: int = DEFAULT_EPISODE_STEPS):
        name = env if env is not None else self.brax_name
        if not name:
            raise ValueError("brax: pass env=<brax env name>, e.g. env='inverted_pendulum'")
        if self.brax_name and env not in (None, self.brax_name):
            raise ValueError(f"{self.brax_name}: env is fixed to {self.brax_name!r}, got"
                             f" {env!r}")
        if isinstance(episode_steps, bool) or not isinstance(episode_steps, int) \
                or episode_steps <= 0:
            raise ValueError(f"brax {name}: episode_steps must be a positive integer, got"
                             f" {episode_steps!r}")
        base = load_brax_env(name, backend)
        self.options = {"env": env, "backend": backend, "episode_steps": episode_steps}
        self.name = self.brax_name or f"brax_{name}"
        self.task_name, self.backend_name = name, backend
        self.task = TASKS.get(name, Task())
        self.episode_steps = episode_steps
        self.q_size, self.qd_size = base.sys.q_size(), base.sys.qd_size()
        self.state_size = self.q_size + self.qd_size
        shapes = _templates(name, backend)
        if shapes.obs.ndim != 1:
            raise ValueError(f"brax {name}: only flat (vector) observations are supported,"
                             f" got obs of shape {shapes.obs.shape}")
        self.obs_size, self.act_size = int(shapes.obs.shape[0]), int(base.action_size)
        super().__init__(base.sys if params is None else params)

    # --- brax plumbing -------------------------------------------------------------
    @property
    def brax_env(self):
        """brax's env object simulating ``self.params`` (a shallow copy of the cached one)."""
        env = copy.copy(load_brax_env(self.task_name, self.backend_name))
        env.sys = self.params
        return env

    def with_params(self, params) -> BraxEnv:
        """The same task (options, time limit) on the physical system ``params``."""
        return type(self)(params=params, **self.options)

    def split(self, x: jax.Array) -> tuple[jax.Array, jax.Array]:
        """``x [q_size + qd_size] -> (q [q_size], qd [qd_size])``."""
        return x[: self.q_size], x[self.q_size :]

    def pipeline_state(self, x: jax.Array):
        """brax's pipeline state at ``x`` (``pipeline_init(q, qd)``)."""
        return self.brax_env.pipeline_init(*self.split(jnp.asarray(x, jnp.float32)))

    def _brax_state(self, x: jax.Array) -> BraxState:
        shapes = _templates(self.task_name, self.backend_name)
        zeros = lambda tree: jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), tree)  # noqa: E731
        ps = self.pipeline_state(x)
        zero = jnp.zeros((), jnp.float32)
        return BraxState(pipeline_state=ps, obs=self._obs(ps), reward=zero, done=zero,
                         metrics=zeros(shapes.metrics), info=zeros(shapes.info))

    def _obs(self, ps) -> jax.Array:
        return self.brax_env._get_obs(ps)

    def transition(self, x: jax.Array, u: jax.Array):
        """brax's step from ``x`` under ``u``: ``(x_next, obs_next, reward [], done [])``."""
        ns = self.brax_env.step(self._brax_state(x), jnp.asarray(u, jnp.float32))
        ps = ns.pipeline_state
        x_next = jnp.concatenate([ps.q, ps.qd]).astype(jnp.float32)
        return (x_next, ns.obs.astype(jnp.float32), jnp.asarray(ns.reward, jnp.float32),
                jnp.asarray(ns.done, jnp.float32))

    # --- PureEnv hooks ---------------------------------------------------------------
    def sample_initial_state(self, key):
        """brax's ``reset(key)``'s ``[q, qd]``: its initial distribution, ``[state_size]``."""
        ps = self.brax_env.reset(key).pipeline_state
        return jnp.concatenate([ps.q, ps.qd]).astype(jnp.float32)

    def next_state(self, x, u):
        """brax's step: ``x [state_size], u [act_size] -> x_next [state_size]``."""
        return self.transition(x, u)[0]

    def reward(self, x, u, x_next):
        """brax's reward of the step from ``x`` under ``u`` (``x_next`` is implied)."""
        return self.transition(x, u)[2]

    def observe(self, x):
        """brax's observation of the state ``x`` (``_get_obs`` of ``pipeline_init``)."""
        return self._obs(self.pipeline_state(x)).astype(jnp.float32)

    def terminated(self, x_next):
        """brax's done as a function of ``x_next`` (tasks in :data:`TASKS`); ``[]``."""
        if self.task.terminated is None:
            raise NotImplementedError(
                f"brax {self.task_name}: no state-only termination is known (step() uses"
                " brax's own done); add a Task to envs_jax.brax_adapter.TASKS")
        return self.task.terminated(self, self.pipeline_state(x_next))

    def deviation_metrics(self, x):
        """Per-step deviations of ``x`` (episode maxima reported), per :data:`TASKS`."""
        return {} if self.task.deviations is None else self.task.deviations(self, x)

    @property
    def action_low(self):
        """brax's action range: ``-1`` per actuator ``[act_size]``."""
        return -jnp.ones((self.act_size,), jnp.float32)

    @property
    def action_high(self):
        """brax's action range: ``+1`` per actuator ``[act_size]``."""
        return jnp.ones((self.act_size,), jnp.float32)

    # --- brax Env interface ------------------------------------------------------------
    def step(self, state, action):
        """One brax step; reward and done are brax's, truncation at ``episode_steps``."""
        action = self.checked_action(action)
        x_next, obs, reward, terminated = self.transition(state.pipeline_state, action)
        return self.advanced(state, x_next, obs, reward, terminated)


class InvertedPendulum(BraxEnv):
    """brax's ``inverted_pendulum`` (cart-pole, reward 1 per step, done at |angle| > 0.2).

    State ``[cart x, hinge angle, cart v, hinge rate]``, observation the same; the action
    in ``[-1, 1]`` is scaled by brax to the motor's ctrl range ``[-3, 3]`` (gear 100).
    """

    brax_name = "inverted_pendulum"


class InvertedDoublePendulum(BraxEnv):
    """brax's ``inverted_double_pendulum`` (reward 10 - tip distance - velocity penalties,
    done when the tip is at height <= 1); state ``[x, hinge1, hinge2, x_dot, w1, w2]``,
    observation ``[x, sin(h1), sin(h2), cos(h1), cos(h2), clip(qd, +-10)]`` ``[8]``.
    """

    brax_name = "inverted_double_pendulum"


def scale_physics(sys, mass_error: float = 0.0, length_error: float = 0.0):
    """A crude model of a brax ``System``: masses ``x (1 + mass_error)``, lengths
    ``x (1 + length_error)``.

    Link offsets (``link.transform.pos``) and centres of mass (``link.inertia.transform
    .pos``) scale with the length; rotational inertia ``i`` with ``mass * length^2``.
    Gravity, time step, gears and joint limits are kept: what a modeller with wrong masses
    and lengths would write (the paper's crude model).
    """
    m, ln = 1.0 + float(mass_error), 1.0 + float(length_error)
    if m <= 0 or ln <= 0:
        raise ValueError(f"mass_error and length_error must be > -1, got {mass_error},"
                         f" {length_error}")
    link = sys.link
    return sys.tree_replace({
        "link.inertia.mass": link.inertia.mass * m,
        "link.inertia.i": link.inertia.i * (m * ln**2),
        "link.inertia.transform.pos": link.inertia.transform.pos * ln,
        "link.transform.pos": link.transform.pos * ln,
    })
