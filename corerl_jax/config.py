"""Sweep configuration: YAML -> frozen dataclasses and structs, validated before anything runs.

The ``env:``, ``prior:`` and ``sweep:`` sections are frozen dataclasses; the ``mixing:``
section (how λ is chosen, shared by every learner) is :class:`corerl_jax.mixing.Mixing`;
each learner's section is its struct (``DDPGConfig``, ``TD3Config``, ``SACConfig``,
``PPOConfig``, ``TRPOConfig`` in
:mod:`corerl_jax.learners`), built and validated by its ``create``. Unknown keys, wrong
types and out-of-range values raise :class:`ConfigError` naming the field
(``ddpg.batch_size``) and what was expected; a key that moved names its new place.
Nothing here is mutated after loading: CLI overrides build a new config with
``dataclasses.replace``. Importing this module imports no jax (the launcher reads configs
before it sets the host devices): the structs are imported where they are used.
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

import yaml

from corerl_jax import fields
from corerl_jax.fields import ConfigError, coerce

if typing.TYPE_CHECKING:  # imported on first use below: they import jax
    from corerl_jax.learners.ddpg import DDPGConfig
    from corerl_jax.learners.ppo import PPOConfig
    from corerl_jax.learners.sac import SACConfig
    from corerl_jax.learners.td3 import TD3Config
    from corerl_jax.learners.trpo import TRPOConfig
    from corerl_jax.mixing import Mixing

__all__ = ["ALGOS", "ON_POLICY", "Config", "ConfigError", "EnvConfig", "PriorConfig",
           "SweepConfig", "axis_keys", "from_dict", "load", "to_dict", "validate"]


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """The ``env:`` YAML section: which env to build and its keyword arguments.

    ``envs_jax.make(name, **params)`` receives ``params``: overrides of the TRUE system's
    physical constants and the env's options (car_following: ``data``, ``follower``,
    ``random_push``, ``data_seed``; racecar: ``max_seconds``, ``track``); see the env
    modules, docs/car_following.md and docs/torcs.md.
    """

    name: str = "cartpole"
    # Keyword arguments of envs_jax.make: the TRUE system's physical constants
    # ({masspole: 0.2}) and the env's options (car_following: data, follower,
    # random_push; racecar: track, max_seconds).
    params: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class PriorConfig:
    """The ``prior:`` YAML section: the control prior's kind and its options.

    ``kind`` is one the env's registry entry accepts (``envs_jax.prior_kinds``) or an import
    path ``module:factory`` of a factory ``(env, options) -> prior``; ``options`` is the
    factory's ``options`` mapping (``corerl_jax.priors``, ``corerl_jax.priors.from_sim``;
    docs/priors.md, docs/extending.md).
    """

    # cartpole: hinf | lqr; car_following: bang_bang | pd; racecar: pid; any env:
    # lqr_from_sim | hinf_from_sim (corerl_jax.priors.from_sim) or a factory "module:function"
    kind: str = "hinf"
    # Extra keyword arguments of the env's prior factory (e.g. the cartpole's model_error).
    options: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """The ``sweep:`` YAML section: the grid (seeds x lambdas, adaptive) and how it runs.

    Fields are explained by the comments below and README.md's "The sweep"; the CLI flags
    (``--seeds``, ``--lams``, ...) replace them (``sweep.apply_overrides``).
    """

    seeds: int = 6  # runs per variant; run i of every variant shares its random keys
    seed: int = 0  # base seed of the whole sweep
    lams: tuple = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0)  # fixed-lambda variants
    adaptive: bool = True  # also run the adaptive-lambda variant
    episodes: int = 1500
    chunk_episodes: int = 25  # episodes per compiled call (progress/checkpoint granularity)
    eval_every: int = 10  # deterministic evaluation every k episodes (0: never)
    host_devices: int = 0  # CPU only: split the grid over this many devices (0: one per core)
    # A checkpoint (see --resume) is saved after a chunk once checkpoint_minutes have
    # passed since the last one, or every checkpoint_every chunks (0: not by count), and
    # always when the sweep is stopped (Ctrl-C, SIGTERM, SIGUSR1) and at its end; both 0:
    # no checkpoints at all
    checkpoint_every: int = 0
    checkpoint_minutes: float = 10.0
    keep_checkpoints: int = 2  # how many of the newest checkpoints to keep
    # More grid axes, {KEY: [values]}: KEY is ALGO.FIELD or mixing.FIELD, a traced
    # hyperparameter (ddpg.actor_lr, ppo.clip_eps, mixing.lam_max), or prior.OPTION
    # (prior.model_error); the grid is axes x variants x seeds, one program
    # (corerl_jax.grid; CLI: --grid KEY=v1,v2)
    axes: dict = dataclasses.field(default_factory=dict)
    # Experiment trackers, one run per (axis point, variant, seed): any of TRACKERS
    # (corerl_jax.sweep.trackers; pip install .[trackers]; CLI: --log tensorboard,mlflow)
    log: tuple = ()


@dataclasses.dataclass(frozen=True)
class Config:
    """The whole YAML file: ``algo`` (ddpg | td3 | sac | ppo | trpo) and one object per section.

    Built and validated by :func:`load` / :func:`from_dict`; a run uses the ``algo``'s own
    learner struct with the shared ``mixing`` section in it (:attr:`learner`). Each
    section's class says where its fields are explained.
    """

    algo: str = "ddpg"
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    prior: PriorConfig = dataclasses.field(default_factory=PriorConfig)
    sweep: SweepConfig = dataclasses.field(default_factory=SweepConfig)
    mixing: Mixing = dataclasses.field(default_factory=lambda: _mixing_cls()())
    ddpg: DDPGConfig = dataclasses.field(default_factory=lambda: config_class("ddpg")())
    td3: TD3Config = dataclasses.field(default_factory=lambda: config_class("td3")())
    sac: SACConfig = dataclasses.field(default_factory=lambda: config_class("sac")())
    ppo: PPOConfig = dataclasses.field(default_factory=lambda: config_class("ppo")())
    trpo: TRPOConfig = dataclasses.field(default_factory=lambda: config_class("trpo")())

    @property
    def learner(self):
        """The configured learner's struct (``cfg.ddpg``, ...) holding ``cfg.mixing``."""
        return getattr(self, self.algo).replace(mixing=self.mixing)


ALGOS = ("ddpg", "td3", "sac", "ppo", "trpo")
ON_POLICY = ("ppo", "trpo")
_STRUCTS = {"DDPGConfig": "ddpg", "TD3Config": "td3", "SACConfig": "sac", "PPOConfig": "ppo",
            "TRPOConfig": "trpo"}
TRACKERS = ("tensorboard", "mlflow", "wandb")


def config_class(algo: str):
    """The struct of ``algo``'s section (``corerl_jax.learners.config_class``, imported here
    on first use: it imports jax)."""
    from corerl_jax.learners import config_class as cls_of

    return cls_of(algo)


def _mixing_cls():
    from corerl_jax.mixing import Mixing

    return Mixing


def __getattr__(name: str):
    """``config.DDPGConfig``, ``config.Mixing``, ...: the structs, imported on first use."""
    if name in _STRUCTS:
        return config_class(_STRUCTS[name])
    if name == "Mixing":
        return _mixing_cls()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
# the plain dataclass sections (set below Config's definition)
SECTIONS: dict[str, type] = {"env": EnvConfig, "prior": PriorConfig, "sweep": SweepConfig}


def section_dict(section) -> dict:
    """A learner struct's (or the mixing section's) own fields as a mapping, no ``mixing``."""
    return {f.name: getattr(section, f.name) for f in dataclasses.fields(section)
            if f.name != "mixing"}


def _mixing(data: Any) -> Mixing:
    """The ``mixing:`` section of a sweep config (``lam``/``adaptive`` are the variants')."""
    from corerl_jax.mixing import SET_BY_VARIANT, Mixing

    for name in SET_BY_VARIANT:
        if isinstance(data, dict) and name in data:
            raise ConfigError(f"mixing.{name}: set by the sweep's variants; write sweep.lams"
                              " and sweep.adaptive instead")
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"mixing: expected a mapping, got {data!r}")
    return Mixing.create(**(data or {}))


def _learner(algo: str, data: Any, mixing: Mixing):
    """The ``{algo}:`` section as the learner's struct, built by its ``create``."""
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"{algo}: expected a mapping, got {data!r}")
    data = dict(data or {})
    if "mixing" in data:
        raise ConfigError(f"{algo}.mixing: the mixing section is shared by every learner;"
                          " write it at the top level (mixing:)")
    return config_class(algo).create(**data, mixing=mixing)


def _build(data: Any) -> Config:
    from corerl_jax.mixing import Mixing

    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a mapping, got {data!r}")
    names = [f.name for f in dataclasses.fields(Config)]
    unknown = sorted(set(map(str, data)) - set(names))
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in top level; expected some of"
                          f" {sorted(names)}")
    kwargs: dict[str, Any] = {}
    if "algo" in data:
        kwargs["algo"] = coerce(data["algo"], str, "algo")
    algo = kwargs.get("algo", "ddpg")
    for name, cls in SECTIONS.items():
        if name in data:
            kwargs[name] = cls(**fields.build_kwargs(cls, data[name], name))
    mixing = kwargs["mixing"] = _mixing(data.get("mixing"))
    for name in ALGOS:  # every section is checked; the active one holds the mixing section
        if name in data or name == algo:
            kwargs[name] = _learner(name, data.get(name), mixing if name == algo else Mixing())
    return Config(**kwargs)


def _check_prior_kind(env_name: str, kind: str) -> None:
    """The env's registry entry names the prior kinds it accepts (``envs_jax.prior_kinds``).

    Names only: an unknown env or an import path (``module:Class``, ``module:factory``) is
    checked when it is built (``corerl_jax.extend``), before compiling.
    """
    import envs_jax

    if envs_jax.is_import_path(env_name) or env_name not in envs_jax.names():
        return
    try:
        envs_jax.check_prior_kind(env_name, kind)
    except ValueError as e:
        raise ConfigError(str(e)) from None


def validate(cfg: Config) -> Config:
    """Check ranges and choices of a built config; returns it, normalised.

    A learner section is checked by its struct's ``create`` (the one place its choices
    are validated), again here so that a config built with ``dataclasses.replace`` is
    checked too; the active one is given the shared ``mixing`` section.
    """
    from corerl_jax.mixing import Mixing

    if cfg.algo not in ALGOS:
        raise ConfigError(f"algo: expected one of {list(ALGOS)}, got {cfg.algo!r}")
    _check_prior_kind(cfg.env.name, cfg.prior.kind)
    s = cfg.sweep
    for name in ("seeds", "episodes", "chunk_episodes"):
        fields.positive(getattr(s, name), f"sweep.{name}")
    for name in ("eval_every", "host_devices", "seed", "checkpoint_every", "checkpoint_minutes"):
        fields.positive(getattr(s, name), f"sweep.{name}", allow_zero=True)
    fields.positive(s.keep_checkpoints, "sweep.keep_checkpoints")
    lams = []
    for i, lam in enumerate(s.lams):
        v = coerce(lam, float, f"sweep.lams[{i}]")
        fields.positive(v, f"sweep.lams[{i}]", allow_zero=True)
        lams.append(v)
    if len(set(lams)) != len(lams):
        raise ConfigError(f"sweep.lams: values must be distinct, got {lams}")
    bad = [x for x in s.log if x not in TRACKERS]
    if bad or len(set(s.log)) != len(s.log):
        raise ConfigError(f"sweep.log: expected distinct names out of {list(TRACKERS)}, got"
                          f" {list(s.log)}")
    if not lams and not s.adaptive:
        raise ConfigError("sweep: no variant to run (sweep.lams is empty and sweep.adaptive false)")
    mixing = Mixing.create(**section_dict(cfg.mixing))
    sections = {algo: _learner(algo, section_dict(getattr(cfg, algo)),
                               mixing if algo == cfg.algo else getattr(cfg, algo).mixing)
                for algo in ALGOS}
    if cfg.algo in ON_POLICY:  # an iteration is n_envs whole episodes
        n_envs = sections[cfg.algo].n_envs
        for name in ("episodes", "chunk_episodes"):
            if getattr(s, name) % n_envs:
                raise ConfigError(
                    f"sweep.{name}: expected a multiple of {cfg.algo}.n_envs ({n_envs}): each"
                    f" {cfg.algo} iteration trains on n_envs whole episodes; got"
                    f" {getattr(s, name)}")
    cfg = dataclasses.replace(cfg, mixing=mixing, **sections)
    axes = _validate_axes(cfg) if s.axes else {}
    return dataclasses.replace(cfg, sweep=dataclasses.replace(s, lams=tuple(lams), axes=axes))


def axis_keys(algo: str) -> tuple[str, ...]:
    """The keys a ``sweep.axes`` entry may name for ``algo`` (besides ``prior.OPTION``).

    ``{algo}.FIELD`` for the traced fields of the learner's struct and ``mixing.FIELD``
    for those of the mixing section (``lam`` and ``adaptive`` come from the variants):
    changing them needs no new compilation.
    """
    from corerl_jax.mixing import SET_BY_VARIANT, Mixing

    own = [f"{algo}.{n}" for n in fields.traced_names(config_class(algo)) if n != "mixing"]
    mix = [f"mixing.{n}" for n in Mixing.traced_names() if n not in SET_BY_VARIANT]
    return (*own, *mix)


def _axis_target(cfg: Config, key: str) -> tuple[str, str]:
    """``(section, field)`` of a ``sweep.axes`` key, or a one-line error naming the key."""
    from corerl_jax.mixing import MOVED_TO_MIXING

    section, _, name = key.partition(".")
    if section == "prior" and name.isidentifier():
        return section, name
    if section == cfg.algo and name in MOVED_TO_MIXING:
        raise ConfigError(f"sweep.axes: {key} moved; write {MOVED_TO_MIXING[name]} instead")
    if key not in axis_keys(cfg.algo):
        raise ConfigError(f"sweep.axes: unknown key {key!r}; expected one of"
                          f" {list(axis_keys(cfg.algo))} (the traced hyperparameters), or"
                          " prior.OPTION (a numeric option of the prior, e.g."
                          " prior.model_error)")
    return section, name


def _with_value(cfg: Config, section: str, name: str, value) -> Config:
    """``cfg`` with one axis value in place (and no axes)."""
    target = cfg.mixing if section == "mixing" else getattr(cfg, section)
    return dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, axes={}),
                               **{section: target.replace(**{name: value})})


def _validate_axes(cfg: Config) -> dict[str, tuple]:
    """``sweep.axes`` checked and normalised: ``{KEY: (value, ...)}`` in the given order.

    Each KEY must be one of :func:`axis_keys` or ``prior.OPTION``, each value list
    non-empty and distinct, and the config with each value in place must validate: a bad
    value fails here, naming the key and the value, before anything is built. A
    ``prior.OPTION`` key takes numbers; its priors are built (and a value that cannot be
    built is refused) by ``sweep.make_priors``, still before compiling.
    """
    from corerl_jax.mixing import Mixing

    if not isinstance(cfg.sweep.axes, dict):
        raise ConfigError(f"sweep.axes: expected a mapping KEY: [values], got {cfg.sweep.axes!r}")
    out: dict[str, tuple] = {}
    for key, values in cfg.sweep.axes.items():
        section, name = _axis_target(cfg, str(key))
        field = f"sweep.axes.{key}"
        if not isinstance(values, list | tuple) or not values:
            raise ConfigError(f"{field}: expected a non-empty list of values, got {values!r}")
        # a CLI value is text: read it as YAML does ("5" -> 5; "1e-3" stays text, a float)
        values = [yaml.safe_load(v) if isinstance(v, str) else v for v in values]
        cls = {"prior": None, "mixing": Mixing}.get(section) or config_class(cfg.algo)
        hint = float if section == "prior" else typing.get_type_hints(cls)[name]
        coerced = tuple(coerce(v, hint, f"{field}[{i}]") for i, v in enumerate(values))
        if len(set(coerced)) != len(coerced):
            raise ConfigError(f"{field}: values must be distinct, got {list(coerced)}")
        if section != "prior":  # a prior.* value is checked by sweep.make_priors
            for v in coerced:
                try:
                    validate(_with_value(cfg, section, name, v))
                except ConfigError as e:
                    raise ConfigError(f"{field}: value {v!r} is not valid: {e}") from None
        out[str(key)] = coerced
    return out


def from_dict(data: dict) -> Config:
    """Build and validate a config from a (YAML-loaded) mapping."""
    return validate(_build(data))


def load(path: str | Path) -> Config:
    """Read a YAML config file, or the packaged config of that name (``cartpole_ddpg_cpu``,
    :mod:`corerl_jax.configs`; an existing path wins); errors name the file and the field."""
    from corerl_jax import configs

    path = configs.find(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    try:
        return from_dict(data or {})
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def to_dict(cfg: Config) -> dict:
    """Plain, JSON-ready mapping of a config (tuples as lists), as its YAML file has it:
    the mixing section once, without the variants' ``lam`` and ``adaptive``."""
    from corerl_jax.mixing import SET_BY_VARIANT, Mixing

    def convert(x: Any) -> Any:
        if isinstance(x, Mixing):
            return {k: convert(v) for k, v in section_dict(x).items() if k not in SET_BY_VARIANT}
        if dataclasses.is_dataclass(x):
            return {f.name: convert(getattr(x, f.name)) for f in dataclasses.fields(x)
                    if not (f.name == "mixing" and x is not cfg)}
        if isinstance(x, tuple | list):
            return [convert(v) for v in x]
        if isinstance(x, dict):
            return {k: convert(v) for k, v in x.items()}
        return x

    return convert(cfg)

