"""Pure-JAX environments of the CORE-RL experiments, behind brax's ``Env`` interface.

``envs_jax.make("cartpole", masspole=0.2)`` builds an env; the same classes are
registered with brax (``brax.envs.get_environment("corerl_cartpole")``) by
:func:`register_with_brax`.
``envs_jax.make("car_following", data="generated", follower="replay", random_push=True)``
builds the car-following task (options and physical overrides as keyword arguments).

Your own system needs no edit here: ``envs_jax.register("my_env", MyEnv, priors={...})``
from your code, or name the class by import path, ``envs_jax.make("mypkg.mod:MyEnv")``
(in a config: ``env.name: mypkg.mod:MyEnv``). brax's own tasks are wrapped by
:mod:`envs_jax.brax_adapter` (``inverted_pendulum``, ``inverted_double_pendulum``), MuJoCo
Playground's dm_control-suite tasks by :mod:`envs_jax.playground_adapter`
(``playground_cartpole_balance``, ...; the optional extra ``.[playground]``), and any
continuous-action gymnax env by :mod:`envs_jax.gymnax_adapter`, named ``gymnax:<name>``
(``gymnax:Pendulum-v1``; the optional extra ``.[gymnax]``).

Each registry entry names the priors its env accepts, ``kind -> "module:factory"`` (a
factory is ``(env, options) -> prior pytree``, resolved only when used); every env also
accepts the simulator-synthesized kinds :data:`GENERIC_PRIORS` and a factory given by
import path (``prior.kind: mypkg.mod:make_prior``). ``corerl_jax.sweep.make_prior`` is the
one place that turns an entry into a prior.

Importing this package imports nothing else: an entry's module (and brax, MuJoCo,
Playground or gymnax behind an adapter) is imported when that env is first built or looked
up, so a cartpole run never waits for brax and MuJoCo.
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import io
import sys
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from envs_jax.base import PureEnv


@dataclasses.dataclass(frozen=True)
class Entry:
    """One registered env: its class and the priors it accepts, ``kind -> factory``.

    A factory is a callable ``(env, options: dict) -> prior pytree`` or its import path
    ``"module:function"`` (imported only when that prior is built). The first kind is the
    env's default (the paper's prior for the built-in tasks).
    """

    cls: type[PureEnv]
    priors: Mapping[str, str | Callable]


# Priors synthesized from any env's own simulator (corerl_jax.priors.from_sim), accepted by all.
GENERIC_PRIORS: dict[str, str] = {
    "lqr_from_sim": "corerl_jax.priors.from_sim:lqr_from_sim",
    "hinf_from_sim": "corerl_jax.priors.from_sim:hinf_from_sim",
}

_FACTORIES = "corerl_jax.priors"
# Built-in envs: the class by import path, imported when first used (entry()).
_BUILTIN: dict[str, tuple[str, dict[str, str] | None]] = {
    "car_following": ("envs_jax.car_following:CarFollowingEnv", {
        "bang_bang": f"{_FACTORIES}:car_bang_bang", "pd": f"{_FACTORIES}:car_pd"}),
    "cartpole": ("envs_jax.cartpole:CartPoleEnv", {
        "hinf": f"{_FACTORIES}:cartpole_hinf", "lqr": f"{_FACTORIES}:cartpole_lqr"}),
    "inverted_double_pendulum": ("envs_jax.brax_adapter:InvertedDoublePendulum", {}),
    "inverted_pendulum": ("envs_jax.brax_adapter:InvertedPendulum", {}),
    # built without MuJoCo Playground installed: a one-line error naming the extra.
    # None: the class's own ``priors``. (= playground_adapter.CLASSES, tested)
    **{f"playground_{task}": (f"envs_jax.playground_adapter:{cls}", None) for task, cls in (
        ("cartpole_balance", "CartpoleBalance"), ("cartpole_swingup", "CartpoleSwingup"),
        ("acrobot_swingup", "AcrobotSwingup"), ("pendulum_swingup", "PendulumSwingup"))},
    "racecar": ("envs_jax.racecar:RacecarEnv", {"pid": f"{_FACTORIES}:racecar_pid"}),
}
_REGISTRY: dict[str, Entry] = {}  # resolved built-ins and every register()ed env
# Name schemes "<scheme>:<name>" (not import paths): scheme -> the module whose
# env_class(name) and priors(name) give the entry (imported when such a name is used).
SCHEMES: dict[str, str] = {"gymnax": "envs_jax.gymnax_adapter"}


def names() -> list[str]:
    """Names accepted by :func:`make` (besides import paths ``module:Class``)."""
    return sorted({*_BUILTIN, *_REGISTRY})


def is_import_path(name: str) -> bool:
    """Whether ``name`` is an import path ``module:attribute`` rather than a registry name
    (or a scheme name such as ``gymnax:Pendulum-v1``, :data:`SCHEMES`)."""
    return ":" in name and not is_scheme_name(name)


def is_scheme_name(name: str) -> bool:
    """Whether ``name`` is ``<scheme>:<name>`` of a :data:`SCHEMES` adapter."""
    return name.partition(":")[0] in SCHEMES


def load_object(path: str, what: str):
    """The object ``attribute`` of module ``module`` named by ``path = "module:attribute"``.

    Raises ``ValueError`` (one line, naming ``what`` and the path) when the module cannot be
    imported or has no such attribute.
    """
    module_name, _, attr = path.partition(":")
    if not module_name or not attr:
        raise ValueError(f"{what} {path!r}: expected an import path 'module:attribute'")
    try:
        module = importlib.import_module(module_name)
    except ImportError as e:
        raise ValueError(f"{what} {path!r}: cannot import module {module_name!r} ({e})"
                         ) from None
    obj = module
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"{what} {path!r}: module {module_name!r} has no attribute"
                             f" {attr!r}")
        obj = getattr(obj, part)
    return obj


def _check_env_class(cls, where: str) -> type[PureEnv]:
    from envs_jax.base import PureEnv

    if not (isinstance(cls, type) and issubclass(cls, PureEnv)):
        raise ValueError(f"{where} is not a PureEnv subclass (envs_jax.base.PureEnv), got"
                         f" {cls!r}")
    return cls


def register(name: str, cls: type[PureEnv], priors: Mapping[str, str | Callable] | None = None,
             *, overwrite: bool = False) -> None:
    """Register ``cls`` as env ``name`` (and with brax as ``corerl_<name>``), from any module.

    Args:
      name: the name configs use (``env.name``); no ``:`` (that marks an import path).
      cls: a :class:`PureEnv` subclass, built as ``cls(**env.params)``.
      priors: the prior kinds it accepts, ``kind -> factory`` (a callable
        ``(env, options) -> prior`` or its import path); :data:`GENERIC_PRIORS` and
        import-path kinds are accepted in addition. Default: the class's ``priors``
        attribute if it has one, else none.
      overwrite: replace an existing entry of that name (else it is an error).
    """
    if not isinstance(name, str) or not name or ":" in name:
        raise ValueError(f"register: name must be a non-empty string without ':', got {name!r}")
    _check_env_class(cls, f"register({name!r}): cls")
    if name in names() and not overwrite:
        raise ValueError(f"register: env {name!r} is already registered (pass overwrite=True)")
    priors = dict(getattr(cls, "priors", {}) if priors is None else priors)
    for kind, factory in priors.items():
        if not isinstance(kind, str) or not kind or is_import_path(kind):
            raise ValueError(f"register({name!r}): prior kind must be a name without ':',"
                             f" got {kind!r}")
        if not (callable(factory) or (isinstance(factory, str) and is_import_path(factory))):
            raise ValueError(f"register({name!r}): prior {kind!r} must be a callable or an"
                             f" import path 'module:function', got {factory!r}")
    _REGISTRY[name] = Entry(cls, priors)
    if "brax.envs" in sys.modules:  # registered with brax already: this one too
        register_with_brax([name])


def entry(name: str) -> Entry:
    """The registry entry of ``name``, or of the class at import path ``name``.

    An import-path class accepts the priors of its ``priors`` class attribute (if any).
    A scheme name ``gymnax:<name>`` is built by its adapter (:data:`SCHEMES`).
    ``ValueError`` (one line) for an unknown name, a bad path or a non-``PureEnv``.
    """
    if is_scheme_name(name):
        if name not in _REGISTRY:
            scheme, _, sub = name.partition(":")
            adapter = importlib.import_module(SCHEMES[scheme])
            _REGISTRY[name] = Entry(adapter.env_class(sub), adapter.priors(sub))
        return _REGISTRY[name]
    if is_import_path(name):
        cls = _check_env_class(load_object(name, "env"), f"env {name!r}")
        return Entry(cls, dict(getattr(cls, "priors", {})))
    if name not in _REGISTRY:
        if name not in _BUILTIN:
            raise ValueError(f"unknown env {name!r}; expected one of {names()} or an import"
                             " path 'module:Class'")
        path, priors = _BUILTIN[name]
        cls = load_object(path, f"env {name!r}")
        _REGISTRY[name] = Entry(cls, dict(cls.priors if priors is None else priors))
    return _REGISTRY[name]


def prior_kinds(name: str) -> list[str]:
    """Prior kinds env ``name`` accepts by name: its own, then :data:`GENERIC_PRIORS`."""
    own = list(entry(name).priors)
    return own + [k for k in GENERIC_PRIORS if k not in own]


def check_prior_kind(name: str, kind: str) -> None:
    """``ValueError`` (one line) unless env ``name`` accepts prior ``kind`` by name or path."""
    if is_import_path(kind):
        return
    own = list(entry(name).priors)
    if kind not in own and kind not in GENERIC_PRIORS:
        raise ValueError(f"prior.kind: expected one of {own} for env {name!r}, a generic kind"
                         f" {list(GENERIC_PRIORS)} or an import path 'module:factory', got"
                         f" {kind!r}")


def prior_factory(name: str, kind: str) -> Callable:
    """The factory ``(env, options) -> prior`` of prior ``kind`` for env ``name``.

    ``kind`` is one of :func:`prior_kinds` or an import path ``module:function``.
    ``ValueError`` (one line) for an unknown kind, a bad path or a non-callable.
    """
    if is_import_path(kind):
        factory = load_object(kind, "prior.kind")
    else:
        check_prior_kind(name, kind)
        own = entry(name).priors
        factory = own.get(kind, GENERIC_PRIORS.get(kind))
        if isinstance(factory, str):
            factory = load_object(factory, f"prior {kind!r}")
    if not callable(factory):
        raise ValueError(f"prior.kind {kind!r}: not callable; expected a factory"
                         f" (env, options) -> prior, got {factory!r}")
    return factory


def make(name: str, **param_overrides) -> PureEnv:
    """Build the environment ``name`` (registered, or ``module:Class``) with some options."""
    return entry(name).cls(**param_overrides)


def register_with_brax(which: list[str] | None = None) -> None:
    """Register envs ``which`` (default: all) with brax as ``corerl_<name>``.

    Imports brax (and, for all, the brax and Playground adapters); after it every
    :class:`PureEnv` is also an instance of brax's ``Env``.
    """
    from envs_jax.base import PureEnv

    with contextlib.redirect_stdout(io.StringIO()):  # mujoco prints about optional 'warp'
        from brax import envs as brax_envs
        from brax.envs.base import Env as BraxEnv
    BraxEnv.register(PureEnv)
    for name in names() if which is None else which:
        brax_envs.register_environment(f"corerl_{name}", entry(name).cls)


_MODULES = ("base", "brax_adapter", "car_following", "cartpole", "gymnax_adapter",
            "playground_adapter", "racecar")


def __getattr__(name: str):
    """``envs_jax.cartpole`` etc. and ``PureEnv``, imported on first use."""
    if name in _MODULES:
        return importlib.import_module(f"{__name__}.{name}")
    if name == "PureEnv":
        return importlib.import_module(f"{__name__}.base").PureEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["GENERIC_PRIORS", "Entry", "PureEnv", "brax_adapter", "car_following", "cartpole",
           "check_prior_kind", "entry", "gymnax_adapter", "is_import_path", "is_scheme_name",
           "load_object", "make", "names",
           "playground_adapter", "prior_factory", "prior_kinds", "racecar", "register",
           "register_with_brax"]
