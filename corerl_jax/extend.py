"""A config's env and prior, built through the registry and checked before anything compiles.

A user's env or prior that is wrong is a one-line :class:`ConfigError` here, found by
``jax.eval_shape``: nothing runs or compiles.
"""

from __future__ import annotations

import inspect
import os
import traceback

import jax
import jax.numpy as jnp
import numpy as np

import envs_jax
from corerl_jax.config import ConfigError


def make_env(name: str, params: dict) -> envs_jax.PureEnv:
    """``envs_jax.make(name, **params)``, checked; bad names and parameters are ``ConfigError``."""
    try:
        env = envs_jax.make(name, **params)
    except (TypeError, ValueError) as e:
        raise ConfigError(f"env: {e}") from None
    check_env(env, name)
    return env


def check_env(env: envs_jax.PureEnv, name: str) -> None:
    """``ConfigError`` unless ``env`` declares positive sizes that ``reset`` agrees with."""
    for attr in ("obs_size", "act_size", "episode_steps"):
        v = getattr(env, attr)
        if not isinstance(v, int | np.integer) or v <= 0:
            raise ConfigError(f"env {name!r}: {attr} must be a positive integer, got {v!r}")
    check_hooks(env, name)  # first: a broken hook is named, not "reset() fails"
    try:
        state = jax.eval_shape(env.reset, jax.ShapeDtypeStruct((2,), jnp.uint32))
        low, high = jnp.shape(env.action_low), jnp.shape(env.action_high)
    except Exception as e:  # a user's hook: any error is reported as a config error
        raise ConfigError(f"env {name!r}: reset() or the action bounds fail: "
                          f"{type(e).__name__}: {_first_line(e)}") from None
    want = {"obs": (env.obs_size,), "pipeline_state": (env.physical_state_size,)}
    for field, shape in want.items():
        got = getattr(state, field).shape
        if got != shape:
            raise ConfigError(f"env {name!r}: reset() gives {field} of shape {got}, expected"
                              f" {shape} (obs_size / state_size)")
    for what, got in (("action_low", low), ("action_high", high)):
        if got != (env.act_size,):
            raise ConfigError(f"env {name!r}: {what} has shape {got}, expected"
                              f" ({env.act_size},)")


def check_hooks(env: envs_jax.PureEnv, name: str) -> None:
    """``ConfigError`` unless every hook traces on the declared shapes and returns them.

    A wrong shape or a tracing error is one line naming the hook, its file and line, instead
    of a long traceback from inside the compiled learner. Only hooks written outside
    ``envs_jax`` are traced (the built-in ones are tested, and brax's are slow to trace).
    """
    if not any(_users(env, hook) for hook in HOOKS):
        return
    n, a = env.physical_state_size, env.act_size
    f32 = jnp.float32
    x = jax.ShapeDtypeStruct((n,), f32)
    u = jax.ShapeDtypeStruct((a,), f32)
    key = jax.ShapeDtypeStruct((2,), jnp.uint32)
    scalar = "a scalar, shape ()"
    checks = (  # hook, abstract arguments, the shape it must return, what that is
        ("sample_initial_state", (key,), (n,), f"the physical state, shape ({n},)"),
        ("next_state", (x, u), (n,), f"the next physical state, shape ({n},)"),
        ("observe", (x,), (env.obs_size,), f"the observation, shape ({env.obs_size},)"),
        ("reward", (x, u, x), (), scalar),
        ("terminated", (x,), (), f"{scalar} (0./1.)"),
    )
    for hook, args, shape, what in checks:
        if not _users(env, hook):
            continue
        out = _trace_hook(env, name, hook, args, what)
        got = getattr(out, "shape", None)
        if got != shape or not (jnp.issubdtype(out.dtype, jnp.number)
                                or out.dtype == jnp.bool_):
            shown = f"shape {got}" if got is not None else type(out).__name__
            raise ConfigError(f"{_where(env, name, hook)} returns {shown}"
                              f"{'' if got is None else ' ' + str(out.dtype)}, expected"
                              f" {what}")
    stats = (("deviation_metrics", (x,)), ("step_stats", (x, u, x)))
    for hook, args in stats:
        if not _users(env, hook):
            continue
        out = _trace_hook(env, name, hook, args, "a dict of scalars")
        bad = {k: getattr(v, "shape", type(v).__name__) for k, v in out.items()
               if getattr(v, "shape", None) != ()} if isinstance(out, dict) else None
        if bad is None or bad:
            raise ConfigError(f"{_where(env, name, hook)} returns"
                              f" {bad or type(out).__name__}, expected a dict of scalars"
                              " (shape ()) by name")
    missing = sorted(set(env.step_stat_reductions) - set(
        jax.eval_shape(env.step_stats, x, u, x)))
    if missing:
        raise ConfigError(f"{_where(env, name, 'step_stats')} lacks {missing}, named in"
                          " step_stat_reductions")
    state = jax.eval_shape(env.reset, key)
    _trace_hook(env, name, "step", (state, u), "a brax State")


HOOKS = ("sample_initial_state", "next_state", "observe", "reward", "terminated",
         "deviation_metrics", "step_stats", "step", "reset", "reset_to")


def _users(env, hook: str) -> bool:
    fn = getattr(type(env), hook, None)
    module = getattr(getattr(fn, "fget", fn), "__module__", None) or ""
    return module != "envs_jax" and not module.startswith("envs_jax.")


def _trace_hook(env, name: str, hook: str, args: tuple, what: str):
    """``jax.eval_shape`` of ``env.<hook>(*args)``; an error is a one-line ConfigError."""
    try:
        return jax.eval_shape(getattr(env, hook), *args)
    except ConfigError:
        raise
    except Exception as e:  # a user's hook: any error is reported as a config error
        kind = type(e).__name__
        hint = ""
        if isinstance(e, jax.errors.TracerBoolConversionError | jax.errors.ConcretizationTypeError):
            hint = (" (a Python if/while/bool on a traced value: use jnp.where or"
                    " jax.lax.cond)")
        raise ConfigError(f"{_where(env, name, hook, e)} cannot be traced on the declared"
                          f" shapes (expected {what}): {kind}: {_first_line(e)}{hint}"
                          ) from None


def _where(env, name: str, hook: str, error: Exception | None = None) -> str:
    """``env 'name': next_state (file:line)``: where the error arose, else the hook's definition."""
    fn = getattr(type(env), hook, None)
    fn = getattr(fn, "fget", fn)
    try:
        path, line = inspect.getsourcefile(fn), inspect.getsourcelines(fn)[1]
    except (TypeError, OSError):
        return f"env {name!r}: {hook}"
    if error is not None:  # the innermost frame in the hook's own file
        for frame in traceback.extract_tb(error.__traceback__):
            if os.path.exists(frame.filename) and os.path.samefile(frame.filename, path):
                line = frame.lineno
    return f"env {name!r}: {hook} ({_short(path)}:{line})"


def _short(path: str) -> str:
    rel = os.path.relpath(path)
    return path if rel.startswith("..") else rel


def make_prior(name: str, env: envs_jax.PureEnv, kind: str, options: dict):
    """The prior ``kind`` for env ``name`` from its factory ``(env, options)``, checked."""
    try:
        factory = envs_jax.prior_factory(name, kind)
    except ValueError as e:
        raise ConfigError(str(e) if str(e).startswith("prior") else f"prior.kind: {e}"
                          ) from None
    try:
        prior = factory(env, dict(options))
    except (TypeError, ValueError) as e:
        msg = str(e)
        raise ConfigError(msg if msg.startswith("prior") else f"prior.options: {msg}"
                          ) from None
    check_prior(prior, env, kind)
    return prior


def check_prior(prior, env: envs_jax.PureEnv, kind: str) -> None:
    """``ConfigError`` unless ``prior`` is a pytree of arrays, ``[obs_size] -> [act_size]``."""
    where = f"prior.kind {kind!r}"
    if not callable(prior):
        raise ConfigError(f"{where}: the factory returned {type(prior).__name__}, not a"
                          " callable prior (a pytree with __call__(obs) -> action)")
    leaves = jax.tree.leaves(prior)
    bad = [x for x in leaves if not isinstance(x, jax.Array | np.ndarray | np.generic
                                               | float | int)]
    if bad or not leaves:
        raise ConfigError(f"{where}: the prior must be a pytree of arrays (e.g. a"
                          " flax.struct.dataclass with array fields and __call__); got"
                          f" {type(prior).__name__} with leaves"
                          f" {[type(x).__name__ for x in (bad or leaves)][:3]}")
    obs = jax.ShapeDtypeStruct((env.obs_size,), jnp.float32)
    try:
        out = jax.eval_shape(lambda p, o: p(o), prior, obs)
    except Exception as e:  # a user's prior: any error is reported as a config error
        raise ConfigError(f"{where}: calling the prior on an observation [{env.obs_size}]"
                          f" fails: {type(e).__name__}: {_first_line(e)}") from None
    if not hasattr(out, "shape") or out.shape != (env.act_size,):
        raise ConfigError(f"{where}: the prior maps an observation [{env.obs_size}] to"
                          f" {getattr(out, 'shape', type(out).__name__)}, expected an action"
                          f" of shape ({env.act_size},)")


def _first_line(e: Exception) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else ""
