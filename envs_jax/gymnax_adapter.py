"""Any continuous-action gymnax env as a :class:`~envs_jax.base.PureEnv`: ``gymnax:<name>``.

Optional: the package ``gymnax`` (``pip install -e ".[gymnax]"``) is imported only when a
``gymnax:`` env is built (``envs_jax.make("gymnax:Pendulum-v1")``, in a config
``env: {name: "gymnax:Pendulum-v1"}``); naming one without it is a one-line error saying so.

Faithful to gymnax: each step rebuilds gymnax's ``EnvState`` from the physical state and
calls gymnax's OWN ``step_env`` (no auto-reset: the learners reset), so its dynamics, its
reward and its termination (``terminated``, no bootstrap) are kept exactly; the
observation is the one its ``step_env`` returns (``get_obs``). The time limit is
``episode_steps`` (default gymnax's ``max_steps_in_episode``: 200 for Pendulum-v1), a
truncation as everywhere in this project, where gymnax's own ``step`` marks it
``truncated``. The initial distribution is gymnax's ``reset_env``, and the action bounds
are its ``action_space(params)``.

The physical state ``x`` is every field of gymnax's ``EnvState`` but ``time`` (carried as
``info["episode_step"]``) and the fields gymnax keeps for rendering only (:data:`TASKS`),
raveled in field order: Pendulum-v1 ``[theta, theta_dot]`` (upright: theta 0; it observes
``[cos, sin, theta_dot]``), MountainCarContinuous-v0 ``[position, velocity]``. Why the state
and not the observation: the learners store physical states (probe states, replay), and a
prior is synthesized by linearizing ``x -> x_next`` in the system's own coordinates.

``params`` is gymnax's ``EnvParams`` pytree, so a crude model is ``params.replace(m=1.6)``
and ``with_params(p)`` the same task on another system; :meth:`GymnaxEnv.crude_params`
scales the masses and lengths :data:`TASKS` names (Pendulum-v1: ``m``, ``l``) for
``corerl_jax.priors.from_sim``. The step is differentiated through gymnax's own
(``with_transition_gradients``, where gymnax supports it). Refused, one line each: a
discrete action space, a non-vector observation, and a step that draws randomness from
its key (this project's steps are functions of ``(x, u)`` alone).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import math
from collections.abc import Callable
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from envs_jax.base import PureEnv

INSTALL_HINT = 'pip install -e ".[gymnax]"'
SCHEME = "gymnax"  # env names "gymnax:<gymnax name>"
_KEY = (0, 0)  # the key gymnax's step_env receives (checked unused: _check_deterministic)


def _angle_error(theta):
    """``theta`` wrapped to ``[-pi, pi)``, gymnax's ``angle_normalize``."""
    return jnp.mod(theta + jnp.pi, 2 * jnp.pi) - jnp.pi


@dataclasses.dataclass(frozen=True)
class Task:
    """What this project knows of a gymnax env beyond gymnax's own code.

    ``render_fields``: ``EnvState`` fields kept for rendering only (left out of the
    physical state, zero when rebuilt); ``mass_fields`` / ``length_fields``: the
    ``EnvParams`` fields a crude model scales; ``no_linear_prior``: why
    ``lqr_from_sim`` / ``hinf_from_sim`` cannot apply (empty: they may);
    ``deviations(x) -> {name: []}``: per-step deviations (episode maxima reported).
    """

    render_fields: tuple[str, ...] = ()
    mass_fields: tuple[str, ...] = ()
    length_fields: tuple[str, ...] = ()
    no_linear_prior: str = ""
    deviations: Callable | None = None


TASKS: dict[str, Task] = {
    # theta_ddot = 3 g / (2 l) sin(theta) + 3 / (m l^2) u: a rod on a pivot, upright at 0
    "Pendulum-v1": Task(
        render_fields=("last_u",), mass_fields=("m",), length_fields=("l",),
        deviations=lambda x: {"abs_angle": jnp.abs(_angle_error(x[0])),
                              "abs_rate": jnp.abs(x[1])}),
    "MountainCarContinuous-v0": Task(no_linear_prior=(
        "MountainCarContinuous-v0 has no equilibrium worth stabilizing: its goal"
        " (position >= 0.45) ends the episode, and a linear law about any equilibrium"
        " below it (the valley's, position -0.52) holds the car away from the goal; use"
        " prior.kind zero or a factory of your own")),
}


def _import_gymnax(what: str):
    """The ``gymnax`` package, or a one-line ``ValueError`` naming the install."""
    try:
        import gymnax
    except ImportError as e:
        raise ValueError(f"{what} needs the optional package gymnax (not importable: {e}):"
                         f" {INSTALL_HINT}") from None
    return gymnax


def available() -> bool:
    """Whether gymnax can be imported."""
    try:
        _import_gymnax("")
    except ValueError:
        return False
    return True


@functools.cache
def load_gymnax_env(name: str):
    """``(env, default EnvParams)`` of gymnax's ``name``, checked (once per process).

    ``ValueError`` (one line) for an unknown name, a discrete action space, a non-vector
    observation or a step that depends on its key.
    """
    gymnax = _import_gymnax(f"env '{SCHEME}:{name}'")
    from gymnax.environments import spaces

    if name not in gymnax.registered_envs:
        raise ValueError(f"gymnax: unknown env {name!r}; expected one of"
                         f" {sorted(gymnax.registered_envs)}")
    env, params = gymnax.make(name)
    space = env.action_space(params)
    if not isinstance(space, spaces.Box):
        raise ValueError(f"gymnax {name}: only continuous (Box) action spaces are supported,"
                         f" got {type(space).__name__}")
    if env.supports_transition_gradients:  # else its step stops gradients: no linearization
        env = env.with_transition_gradients()
    obs, _ = jax.eval_shape(env.reset_env, jax.random.PRNGKey(0), params)
    if obs.ndim != 1:
        raise ValueError(f"gymnax {name}: only flat (vector) observations are supported, got"
                         f" shape {obs.shape}")
    _check_deterministic(name, env, params)
    return env, params


def _check_deterministic(name: str, env, params) -> None:
    """``ValueError`` when gymnax's step from a reset state differs between two keys."""
    _, state = env.reset_env(jax.random.PRNGKey(1), params)
    space = env.action_space(params)
    u = jnp.broadcast_to(jnp.asarray(0.5 * (space.low + space.high), jnp.float32), space.shape)
    a, b = (env.step_env(jax.random.PRNGKey(k), state, u, params)[:4] for k in (2, 3))
    same = jax.tree.map(lambda p, q: bool(np.array_equal(np.asarray(p), np.asarray(q))), a, b)
    if not all(jax.tree.leaves(same)):
        raise ValueError(f"gymnax {name}: its step draws randomness from its key; this"
                         " project's steps are functions of (state, action) alone")


class GymnaxEnv(PureEnv):
    """A gymnax env as a ``PureEnv``: ``GymnaxEnv(env="Pendulum-v1", episode_steps=200)``.

    Keyword options: ``env`` (gymnax's name; fixed by the class ``envs_jax.make`` builds for
    ``gymnax:<name>``), ``episode_steps`` (time limit, default gymnax's
    ``max_steps_in_episode``; it also becomes that field of ``params``), ``params`` (an
    ``EnvParams``: the simulated system, default gymnax's), and any other ``EnvParams``
    field as an override of the TRUE system (``m=1.2``, ``g=9.81``).
    """

    gymnax_name: ClassVar[str] = ""

    def __init__(self, params=None, *, env: str | None = None, episode_steps: int | None = None,
                 **overrides):
        name = env if env is not None else self.gymnax_name
        if not name:
            raise ValueError("gymnax: pass env=<gymnax env name>, e.g. env='Pendulum-v1'")
        if self.gymnax_name and env not in (None, self.gymnax_name):
            raise ValueError(f"gymnax {self.gymnax_name}: env is fixed, got {env!r}")
        gx, default = load_gymnax_env(name)
        base = default if params is None else params
        known = [f.name for f in dataclasses.fields(base) if f.name != "max_steps_in_episode"]
        unknown = sorted(set(overrides) - set(known))
        if unknown:
            hint = " (the time limit is episode_steps)" if "max_steps_in_episode" in unknown \
                else ""
            raise ValueError(f"gymnax {name}: unknown parameter(s) {unknown}{hint}; expected"
                             f" episode_steps or fields of its EnvParams {known}")
        steps = int(base.max_steps_in_episode) if episode_steps is None else episode_steps
        if isinstance(steps, bool) or not isinstance(steps, int) or steps <= 0:
            raise ValueError(f"gymnax {name}: episode_steps must be a positive integer, got"
                             f" {episode_steps!r}")
        self.options = {"env": env, "episode_steps": episode_steps, **overrides}
        self.task_name, self.task = name, TASKS.get(name, Task())
        self.name = f"{SCHEME}:{name}"
        self.episode_steps = steps
        self.no_linear_prior = self.task.no_linear_prior  # read by priors.from_sim
        tmpl = _templates(name)
        self._fields = [f for f in tmpl._fields if f != "time"
                        and f not in self.task.render_fields]
        self._shapes = [tmpl[f].shape for f in self._fields]
        self.state_size = int(sum(math.prod(s) for s in self._shapes))
        self.obs_size = int(tmpl.obs.shape[0])
        self._act_shape = tuple(gx.action_space(default).shape)
        self.act_size = int(math.prod(self._act_shape))
        super().__init__(dataclasses.replace(base, max_steps_in_episode=steps, **overrides))

    # --- gymnax plumbing -----------------------------------------------------------------
    @property
    def gymnax_env(self):
        """gymnax's env object (stateless: its physics is ``self.params``)."""
        return load_gymnax_env(self.task_name)[0]

    def with_params(self, params) -> GymnaxEnv:
        """The same task (time limit) on the system ``params`` (gymnax ``EnvParams``)."""
        out = copy.copy(self)
        out.params = params
        return out

    def crude_params(self, mass_error: float, length_error: float):
        """The crude model for ``corerl_jax.priors.from_sim``: the :data:`TASKS` mass fields
        x ``1 + mass_error``, length fields x ``1 + length_error`` (the rest kept).

        ``ValueError`` when an error is asked for and the task names no such field.
        """
        scale = {**dict.fromkeys(self.task.mass_fields, 1.0 + mass_error),
                 **dict.fromkeys(self.task.length_fields, 1.0 + length_error)}
        if not scale and (mass_error or length_error):
            raise ValueError(f"gymnax {self.task_name}: no mass or length parameter is known"
                             " to perturb (envs_jax.gymnax_adapter.TASKS); use model_error: 0")
        return self.params.replace(**{f: getattr(self.params, f) * s for f, s in scale.items()})

    def gymnax_state(self, x: jax.Array, time=0):
        """gymnax's ``EnvState`` at ``x`` (rendering fields zero, ``time`` given)."""
        tmpl = _templates(self.task_name)
        x = jnp.asarray(x, jnp.float32)
        values, i = {}, 0
        for f, shape in zip(self._fields, self._shapes, strict=True):
            n = math.prod(shape)
            values[f] = x[i : i + n].reshape(shape).astype(tmpl[f].dtype)
            i += n
        for f in tmpl._fields:
            if f not in values:
                values[f] = (jnp.asarray(time, tmpl[f].dtype) if f == "time"
                             else jnp.zeros(tmpl[f].shape, tmpl[f].dtype))
        return tmpl.state_cls(**values)

    def state_vector(self, state) -> jax.Array:
        """The physical state ``[state_size]`` of a gymnax ``EnvState`` (float32)."""
        return jnp.concatenate([jnp.ravel(getattr(state, f)).astype(jnp.float32)
                                for f in self._fields])

    def transition(self, x: jax.Array, u: jax.Array, time=0):
        """gymnax's ``step_env`` from ``x`` under ``u``: ``(x_next, obs_next, reward [],
        terminated [])``; ``time`` is the state's step count (gymnax's ``state.time``)."""
        u = jnp.reshape(jnp.asarray(u, jnp.float32), self._act_shape)
        obs, ns, reward, done, _ = self.gymnax_env.step_env(
            jnp.asarray(_KEY, jnp.uint32), self.gymnax_state(x, time), u, self.params)
        return (self.state_vector(ns), jnp.asarray(obs, jnp.float32),
                jnp.asarray(reward, jnp.float32).reshape(()),
                jnp.asarray(done, jnp.float32).reshape(()))

    # --- PureEnv hooks -------------------------------------------------------------------
    def sample_initial_state(self, key):
        """gymnax's ``reset_env(key)``'s physical state: its initial distribution."""
        return self.state_vector(self.gymnax_env.reset_env(key, self.params)[1])

    def next_state(self, x, u):
        """gymnax's step: ``x [state_size], u [act_size] -> x_next [state_size]``."""
        return self.transition(x, u)[0]

    def reward(self, x, u, x_next):
        """gymnax's reward of the step from ``x`` under ``u`` (``x_next`` is implied)."""
        return self.transition(x, u)[2]

    def observe(self, x):
        """gymnax's observation of the state ``x`` (its ``observe``: ``get_obs``)."""
        key = jnp.asarray(_KEY, jnp.uint32)
        obs = self.gymnax_env.observe(key, self.gymnax_state(x), None, self.params)
        return jnp.asarray(obs, jnp.float32)

    def terminated(self, x_next):
        """gymnax's ``is_terminated`` at ``x_next`` (1.0 / 0.0, ``[]``)."""
        done = self.gymnax_env.is_terminated(self.gymnax_state(x_next), self.params)
        return jnp.asarray(done, jnp.float32).reshape(())

    def deviation_metrics(self, x):
        """Per-step deviations of ``x`` (episode maxima reported), per :data:`TASKS`."""
        return {} if self.task.deviations is None else self.task.deviations(x)

    def _bound(self, which: str) -> jax.Array:
        space = self.gymnax_env.action_space(self.params)
        return jnp.broadcast_to(jnp.asarray(getattr(space, which), jnp.float32),
                                self._act_shape).reshape(self.act_size)

    @property
    def action_low(self):
        """gymnax's ``action_space(params).low`` ``[act_size]`` (Pendulum-v1: -max_torque)."""
        return self._bound("low")

    @property
    def action_high(self):
        """gymnax's ``action_space(params).high`` ``[act_size]``."""
        return self._bound("high")

    # --- brax Env interface --------------------------------------------------------------
    def step(self, state, action):
        """One gymnax step; reward and termination are gymnax's, truncation at
        ``episode_steps`` (gymnax's ``truncated``)."""
        action = self.checked_action(action)
        t = state.info["episode_step"]
        x_next, obs, reward, terminated = self.transition(state.pipeline_state, action, t)
        return self.advanced(state, x_next, obs, reward, terminated)


@dataclasses.dataclass(frozen=True)
class _Template:
    """Shapes and dtypes of gymnax's obs and ``EnvState`` fields (from an abstract reset)."""

    obs: jax.ShapeDtypeStruct
    state_cls: type
    _fields: tuple[str, ...]
    leaves: dict

    def __getitem__(self, field: str) -> jax.ShapeDtypeStruct:
        return self.leaves[field]


@functools.cache
def _templates(name: str) -> _Template:
    env, params = load_gymnax_env(name)
    obs, state = jax.eval_shape(env.reset_env, jax.random.PRNGKey(0), params)
    fields = tuple(f.name for f in dataclasses.fields(state))
    leaves = {f: jax.ShapeDtypeStruct(np.shape(getattr(state, f)),
                                      getattr(getattr(state, f), "dtype", np.int32))
              for f in fields}
    return _Template(obs=obs, state_cls=type(state), _fields=fields, leaves=leaves)


@functools.cache
def env_class(name: str) -> type[GymnaxEnv]:
    """The ``PureEnv`` class of ``gymnax:<name>`` (``GymnaxEnv`` with ``env`` fixed).

    Imports gymnax and checks the env (:func:`load_gymnax_env`); one class per name, so
    ``envs_jax.make("gymnax:Pendulum-v1", m=1.2)`` builds it like any registered env.
    """
    load_gymnax_env(name)
    cls_name = "Gymnax_" + "".join(c if c.isalnum() else "_" for c in name)
    return type(cls_name, (GymnaxEnv,), {"gymnax_name": name, "__module__": __name__,
                                         "__qualname__": cls_name,
                                         "__doc__": f"gymnax's {name} (see GymnaxEnv)."})


# Prior kinds of every gymnax:<name> entry besides lqr_from_sim / hinf_from_sim.
PRIORS: dict[str, dict[str, str]] = {
    "": {"zero": "corerl_jax.priors.from_sim:zero_prior"},
}


def priors(name: str) -> dict[str, str]:
    """The prior kinds of ``gymnax:<name>``'s registry entry, ``kind -> "module:factory"``."""
    return {**PRIORS[""], **PRIORS.get(name, {})}
