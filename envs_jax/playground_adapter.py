"""MuJoCo Playground's (MJX) dm_control-suite tasks as :class:`~envs_jax.base.PureEnv`\\s.

Optional: the package ``playground`` (``pip install -e ".[playground]"``) is imported only
when such an env is built, and naming one without it is a one-line error saying so.

The physical state is ``x = [qpos, qvel]`` (``[nq + nv]``). Each step puts ``x`` into an
MJX ``Data`` (``mjx.make_data`` with ``qpos, qvel`` replaced; ``mjx.step`` recomputes
everything else from them) and calls the Playground env's OWN ``step``: its reward and its
``done`` (NaN in the state: the only termination these tasks have) are kept exactly. The
time limit is ``episode_steps`` (default Playground's ``episode_length``, 1000), a
truncation as everywhere in this project. The initial distribution is Playground's
``reset``.

Two choices, both needed for a prior synthesized by ``jax.jacfwd`` of the step:

- MJX's pure-JAX implementation (``impl="jax"``), not Playground's default ``"warp"``
  (a kernel called from JAX that ``jacfwd`` cannot differentiate).
- The observation is Playground's ``_get_obs`` of the state after ``mjx.forward`` at
  ``x``: a function of the state alone, as dm_control computes it. Playground's own step
  returns the orientation entries of the state BEFORE the step (``mjx.step`` leaves the
  kinematics of its input in ``Data``), a one-step lag; the reward keeps that lag, being
  Playground's own.

``params`` is the MJX ``Model`` pytree (masses, inertias, body offsets, gear, time step),
so ``type(env)(params=m2)`` is the same task on another physical system;
:meth:`PlaygroundEnv.crude_params` (used by ``corerl_jax.priors.from_sim``) and
:func:`scale_physics` build the crude model a prior is designed on. Constraint warm-starts
are not carried between steps (only the cartpole's rail limit at |x| = 1.8 is a
constraint, never reached while balancing).
"""

from __future__ import annotations

import contextlib
import copy
import functools
import io
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from envs_jax.base import PureEnv

INSTALL_HINT = 'pip install -e ".[playground]"'
# This project's names of the adapted dm_control-suite tasks -> Playground's names.
TASKS: dict[str, str] = {
    "playground_cartpole_balance": "CartpoleBalance",
    "playground_cartpole_swingup": "CartpoleSwingup",
    "playground_acrobot_swingup": "AcrobotSwingup",
    "playground_pendulum_swingup": "PendulumSwingup",
}
_HINGE, _SLIDE = 3, 2  # mujoco.mjtJoint values


def _mjx_code():
    """Context for tracing MJX / Playground code: it relies on implicit rank promotion
    (``jax_numpy_rank_promotion="raise"``, as the test suite sets it, would refuse it)."""
    return jax.numpy_rank_promotion("allow")


def available() -> bool:
    """Whether MuJoCo Playground (``mujoco_playground``) can be imported."""
    try:
        _import_playground("")
    except ValueError:
        return False
    return True


def _import_playground(what: str):
    """Playground's dm_control suite, or a one-line ``ValueError`` naming the install."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # mujoco prints about optional warp
            from mujoco_playground import dm_control_suite
    except ImportError:
        raise ValueError(f"{what or 'this env'} needs the optional package MuJoCo Playground"
                         f" (not installed): {INSTALL_HINT}") from None
    return dm_control_suite


@functools.cache
def load_playground_env(task: str, overrides: tuple = (), what: str = ""):
    """Playground's env ``task`` on MJX's JAX implementation (loaded once per process)."""
    suite = _import_playground(what or f"playground task {task!r}")
    if task not in suite.ALL_ENVS:
        raise ValueError(f"playground: unknown dm_control-suite task {task!r}; expected one of"
                         f" {sorted(suite.ALL_ENVS)}")
    with contextlib.redirect_stdout(io.StringIO()):
        return suite.load(task, config_overrides={**dict(overrides), "impl": "jax"})


@functools.cache
def _templates(task: str, overrides: tuple):
    """A Playground State of zeros: its ``Data`` (sized as ``reset`` sizes it) is the
    step's template; obs, metrics and info shapes come from an abstract ``reset``."""
    from mujoco import mjx

    env = load_playground_env(task, overrides)
    cfg = env._config
    data = mjx.make_data(env.mj_model, impl="jax", naconmax=cfg.get("naconmax"),
                         njmax=cfg.get("njmax"))
    with _mjx_code():
        shapes = jax.eval_shape(env.reset, jax.ShapeDtypeStruct((2,), jnp.uint32))
    zeros = jax.tree.map(lambda a: np.zeros(a.shape, a.dtype), shapes.replace(data=None))
    return zeros.replace(data=data)


class PlaygroundEnv(PureEnv):
    """A Playground dm_control-suite task: ``PlaygroundEnv(task="CartpoleBalance")``.

    Keyword options: ``task`` (Playground's name), ``episode_steps`` (time limit, default
    Playground's ``episode_length``), ``config_overrides`` (Playground's config, e.g.
    ``{ctrl_dt: 0.02}``; ``impl`` is always ``"jax"``), ``params`` (an MJX ``Model``: the
    simulated physics, default Playground's). Subclasses fix ``task_name``.
    """

    task_name: ClassVar[str] = ""
    # Prior kinds of the registry entry besides lqr_from_sim / hinf_from_sim.
    priors: ClassVar[dict[str, str]] = {}

    def __init__(self, params=None, *, task: str | None = None, episode_steps: int | None = None,
                 config_overrides: dict | None = None):
        name = task if task is not None else self.task_name
        if not name:
            raise ValueError("playground: pass task=<Playground task>, e.g. task='CartpoleBalance'")
        if self.task_name and task not in (None, self.task_name):
            raise ValueError(f"{self.task_name}: task is fixed to {self.task_name!r}, got {task!r}")
        overrides = dict(config_overrides or {})
        if overrides.get("impl", "jax") != "jax":
            raise ValueError("playground: config_overrides.impl must be 'jax' (jax.jacfwd of"
                             " the step needs MJX's JAX implementation), got"
                             f" {overrides['impl']!r}")
        overrides.pop("impl", None)
        self._overrides = tuple(sorted(overrides.items()))
        registered = next((k for k, v in TASKS.items() if v == name and self.task_name), "")
        base = load_playground_env(name, self._overrides, registered)
        default_steps = int(base._config.episode_length) // int(base._config.action_repeat)
        episode_steps = default_steps if episode_steps is None else episode_steps
        if isinstance(episode_steps, bool) or not isinstance(episode_steps, int) \
                or episode_steps <= 0:
            raise ValueError(f"playground {name}: episode_steps must be a positive integer, got"
                             f" {episode_steps!r}")
        self.options = {"task": task, "episode_steps": episode_steps,
                        "config_overrides": config_overrides}
        self.task = name
        self.name = registered or f"playground_{name}"
        self.episode_steps = episode_steps
        self.dt = float(base.dt)
        mj = base.mj_model
        self.nq, self.nv = int(mj.nq), int(mj.nv)
        self.state_size = self.nq + self.nv
        obs = _templates(name, self._overrides).obs
        _free_data(name, self._overrides)  # built here, outside any trace (it is cached)
        if not hasattr(obs, "ndim") or obs.ndim != 1:
            raise ValueError(f"playground {name}: only flat (vector) observations are supported")
        self.obs_size, self.act_size = int(obs.shape[0]), int(base.action_size)
        limited = np.asarray(mj.actuator_ctrllimited, bool)
        rng = np.asarray(mj.actuator_ctrlrange, np.float32)
        self._low = np.where(limited, rng[:, 0], -1.0).astype(np.float32)
        self._high = np.where(limited, rng[:, 1], 1.0).astype(np.float32)
        # Joints whose qpos are angles / positions (the deviation metrics).
        types, adr = np.asarray(mj.jnt_type), np.asarray(mj.jnt_qposadr)
        self._hinges = adr[types == _HINGE]
        self._slides = adr[types == _SLIDE]
        super().__init__(base.mjx_model if params is None else params)

    # --- Playground plumbing ------------------------------------------------------------
    @property
    def playground_env(self):
        """Playground's env simulating ``self.params`` (a shallow copy of the cached one)."""
        env = copy.copy(load_playground_env(self.task, self._overrides))
        env._mjx_model = self.params  # what its mjx_model property (and step) reads
        return env

    def with_params(self, params) -> PlaygroundEnv:
        """The same task (options, time limit) on the physical system ``params``."""
        return type(self)(params=params, **self.options)

    def crude_params(self, mass_error: float, length_error: float):
        """The crude model for ``corerl_jax.priors.from_sim`` (:func:`scale_physics`)."""
        return scale_physics(self.params, mass_error, length_error)

    def data(self, x: jax.Array, template=None):
        """An MJX ``Data`` holding the state ``x`` (``qpos, qvel``; nothing computed yet)."""
        x = jnp.asarray(x, jnp.float32)
        template = _templates(self.task, self._overrides).data if template is None else template
        return template.replace(qpos=x[: self.nq], qvel=x[self.nq :])

    def _state(self, x: jax.Array, data_template=None):
        """Playground's State at ``x`` (zero reward, done, metrics and info)."""
        return _templates(self.task, self._overrides).replace(data=self.data(x, data_template))

    def _step(self, params, x, u, data_template=None):
        env = copy.copy(self.playground_env)
        env._mjx_model = params
        with _mjx_code():
            ns = env.step(self._state(x, data_template), jnp.asarray(u, jnp.float32))
        x_next = jnp.concatenate([ns.data.qpos, ns.data.qvel]).astype(jnp.float32)
        return x_next, jnp.asarray(ns.reward, jnp.float32), jnp.asarray(ns.done, jnp.float32)

    def transition(self, x: jax.Array, u: jax.Array):
        """Playground's step from ``x`` under ``u``: ``(x_next, reward [], done [])``.

        Its derivatives in ``x, u`` (``jax.jacfwd``, ``jax.jvp``) are those of the same step
        with MJX's constraint solver switched off: exact wherever no constraint is active
        (the cartpole's rail limit), and finite, whereas differentiating MJX's line search
        through an inactive constraint gives NaN (a ``sqrt`` at 0). Not differentiable in
        the physical parameters.
        """

        @jax.custom_jvp
        def step(x, u):
            return self._step(self.params, x, u)

        @step.defjvp
        def step_jvp(primals, tangents):
            free = _without_constraints(self.params)
            data = _free_data(self.task, self._overrides)
            out = step(*primals)
            _, t = jax.jvp(lambda x, u: self._step(free, x, u, data), primals, tangents)
            return out, t

        return step(jnp.asarray(x, jnp.float32), jnp.asarray(u, jnp.float32))

    # --- PureEnv hooks ------------------------------------------------------------------
    def sample_initial_state(self, key):
        """Playground's ``reset(key)``'s ``[qpos, qvel]``: its initial distribution."""
        with _mjx_code():
            d = self.playground_env.reset(key).data
        return jnp.concatenate([d.qpos, d.qvel]).astype(jnp.float32)

    def next_state(self, x, u):
        """Playground's step: ``x [nq + nv], u [act_size] -> x_next``."""
        return self.transition(x, u)[0]

    def reward(self, x, u, x_next):
        """Playground's reward of the step from ``x`` under ``u`` (``x_next`` is implied)."""
        return self.transition(x, u)[1]

    def observe(self, x):
        """Playground's observation of the state ``x`` (``_get_obs`` after ``mjx.forward``)."""
        from mujoco import mjx

        info = _templates(self.task, self._overrides).info
        with _mjx_code():
            d = mjx.forward(self.params, self.data(x))
            return jnp.asarray(self.playground_env._get_obs(d, info), jnp.float32)

    def terminated(self, x_next):
        """Playground's done: a NaN in the state (its only termination); ``[]``."""
        return jnp.any(jnp.isnan(x_next)).astype(jnp.float32)

    def deviation_metrics(self, x):
        """``abs_angle`` (largest hinge angle from 0, wrapped to [-pi, pi]) and ``abs_x``
        (largest slide position), the upright equilibrium being ``qpos = 0``."""
        out = {}
        if self._hinges.size:
            q = x[self._hinges]
            out["abs_angle"] = jnp.max(jnp.abs(jnp.mod(q + jnp.pi, 2 * jnp.pi) - jnp.pi))
        if self._slides.size:
            out["abs_x"] = jnp.max(jnp.abs(x[self._slides]))
        return out

    @property
    def action_low(self):
        """The actuators' ``ctrlrange`` lower ends (``-1`` where unlimited) ``[act_size]``."""
        return jnp.asarray(self._low)

    @property
    def action_high(self):
        """The actuators' ``ctrlrange`` upper ends (``+1`` where unlimited) ``[act_size]``."""
        return jnp.asarray(self._high)

    # --- brax Env interface -------------------------------------------------------------
    def step(self, state, action):
        """One Playground step; reward and done are its own, truncation at ``episode_steps``."""
        action = self.checked_action(action)
        x_next, reward, terminated = self.transition(state.pipeline_state, action)
        return self.advanced(state, x_next, self.observe(x_next), reward, terminated)


class CartpoleBalance(PlaygroundEnv):
    """dm_control's cartpole, balance: starts near upright (``|angle| <= 0.034``); reward
    ``upright * centered * small_control * small_velocity`` in [0, 1] per step. State
    ``[x, angle, x_dot, angle_dot]`` (upright: angle 0), observation ``[x, cos, sin,
    x_dot, angle_dot]``; action in [-1, 1] (gear 10: force in N), dt 0.01 s.
    """

    task_name = "CartpoleBalance"


class CartpoleSwingup(PlaygroundEnv):
    """dm_control's cartpole, swing-up: starts hanging down (angle pi); reward as balance."""

    task_name = "CartpoleSwingup"


class AcrobotSwingup(PlaygroundEnv):
    """dm_control's acrobot (torque at the elbow only), dense swing-up: both angles start
    uniform in [-pi, pi]; reward the tip's closeness to the target above. State
    ``[shoulder, elbow, their rates]`` (upright: 0), observation ``[sin x2, cos x2, rates]``.
    """

    task_name = "AcrobotSwingup"


class PendulumSwingup(PlaygroundEnv):
    """dm_control's pendulum, swing-up: starts at an angle uniform in [0, pi]; reward 1 while
    within 8 degrees of upright. Torque limit 1 N m < m g l = 4.9 N m: only a swing-up
    reaches the top. State ``[angle, rate]``, observation ``[sin, cos, rate]``, dt 0.02 s.
    """

    task_name = "PendulumSwingup"
    priors: ClassVar[dict[str, str]] = {
        "pendulum_energy_lqr": "corerl_jax.priors.swingup:pendulum_energy_lqr"}


CLASSES: dict[str, type[PlaygroundEnv]] = {
    "playground_cartpole_balance": CartpoleBalance,
    "playground_cartpole_swingup": CartpoleSwingup,
    "playground_acrobot_swingup": AcrobotSwingup,
    "playground_pendulum_swingup": PendulumSwingup,
}


_NO_CONSTRAINTS = 1  # mujoco.mjtDisableBit.mjDSBL_CONSTRAINT


def _without_constraints(model):
    """``model`` with MJX's constraint solver disabled (``mjDSBL_CONSTRAINT``)."""
    flags = model.opt.disableflags | _NO_CONSTRAINTS
    return model.replace(opt=model.opt.replace(disableflags=flags))


@functools.cache
def _free_data(task: str, overrides: tuple):
    """An MJX ``Data`` sized for the task without constraints (the step's carry differs)."""
    from mujoco import mjx

    mj = copy.copy(load_playground_env(task, overrides).mj_model)
    mj.opt.disableflags |= _NO_CONSTRAINTS
    return mjx.make_data(mj, impl="jax")


def scale_physics(model, mass_error: float = 0.0, length_error: float = 0.0):
    """A crude model of an MJX ``Model``: masses ``x (1 + mass_error)``, lengths
    ``x (1 + length_error)``.

    Body offsets (``body_pos``), centres of mass (``body_ipos``), sites and geoms scale
    with the length; rotational inertia with ``mass * length^2``. Gravity, time step,
    gears, damping and joint limits are kept: a modeller's wrong masses and lengths.
    """
    m, ln = 1.0 + float(mass_error), 1.0 + float(length_error)
    if not (m > 0 and ln > 0):
        raise ValueError(f"mass_error and length_error must be > -1, got {mass_error},"
                         f" {length_error}")
    return model.replace(
        body_mass=model.body_mass * m,
        body_subtreemass=model.body_subtreemass * m,
        body_inertia=model.body_inertia * (m * ln**2),
        body_pos=model.body_pos * ln,
        body_ipos=model.body_ipos * ln,
        site_pos=model.site_pos * ln,
        geom_pos=model.geom_pos * ln,
        geom_size=model.geom_size * ln,
    )
