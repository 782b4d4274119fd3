"""Sweep configuration: YAML -> frozen dataclasses, validated before anything runs.

Every section is a frozen dataclass; unknown keys, wrong types and out-of-range values
raise :class:`ConfigError` naming the field (``ddpg.batch_size``) and what was expected.
Nothing here is mutated after loading: CLI overrides build a new config with
``dataclasses.replace``.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A config value is missing, unknown or out of range; the message names the field."""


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
    # More grid axes, {KEY: [values]}: KEY is ALGO.FIELD, a traced hyperparameter of the
    # learner (ddpg.actor_lr, ppo.clip_eps), or prior.OPTION (prior.model_error); the grid
    # is axes x variants x seeds, one program (corerl_jax.grid; CLI: --grid KEY=v1,v2)
    axes: dict = dataclasses.field(default_factory=dict)
    # Experiment trackers, one run per (axis point, variant, seed): any of TRACKERS
    # (corerl_jax.sweep.trackers; pip install .[trackers]; CLI: --log tensorboard,mlflow)
    log: tuple = ()


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    """The ``ddpg:`` YAML section: settings of :mod:`corerl_jax.learners.ddpg`.

    Static sizes become ``ddpg.Static`` (part of the compiled program); the traced fields
    become ``ddpg.HParams`` leaves (``[G]`` across a sweep). Fields: the comments below and
    docs/learners.md.
    """

    # Static sizes (part of the compiled program).
    hidden: tuple = (400, 300)
    buffer_size: int = 1_000_000
    batch_size: int = 64
    train_on: str = "u_rl"  # u_rl (reference: the prior is part of the env) | executed
    # How the loop runs (docs/learners.md, "Options of the DDPG loop"): the defaults are
    # this project's choices, the original's are in configs/*_reference_cpu.yaml.
    time_limit: str = "bootstrap"  # bootstrap | terminal (the original: y = r at the limit)
    noise_reset: str = "episode"  # episode | never (the original's OU runs on across episodes)
    train_start: str = "batch"  # batch (buffer >= batch) | more_than_batch (the original)
    lam_schedule: str = "per_step"  # per_step | episode_mean (the original car/TORCS scripts)
    # Traced hyperparameters (may vary inside one compiled sweep).
    actor_lr: float = 1e-4
    critic_lr: float = 1e-3
    gamma: float = 0.99
    tau: float = 0.001
    noise_sigma: float = 0.3  # OU noise, in action units (newtons for the cartpole)
    noise_theta: float = 0.15
    noise_dt: float = 0.01
    lam_max: float = 15.0  # adaptive lambda: lam_max * (1 - exp(-c |td|))
    lam_c: float = 0.3
    lam_warmup: float = 10.0  # constant lambda at episode starts and during the warm-up
    warmup_episodes: int = 50
    lam_floor: float = 0.0  # adaptive lambda >= lam_floor while episode < lam_floor_episodes
    lam_floor_episodes: int = 0


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO (reference settings of the cartpole PPO script as defaults)."""

    # Static sizes (part of the compiled program).
    hidden: tuple = (64, 64)  # policy mean network
    value_hidden: tuple = (64, 64)
    activation: str = "tanh"  # tanh | relu
    n_envs: int = 40  # episodes per update: 40 x 100 steps = the reference's 4000-step batch
    minibatch_size: int = 32
    epochs: int = 10
    normalize_obs: bool = False  # the networks see running-normalised states; the prior never
    reward_scaling: bool = True  # rewards / running std, clipped to +-10
    clip_value: bool = True
    # Traced hyperparameters.
    lr: float = 1e-3
    gamma: float = 0.98
    gae_lambda: float = 0.95
    clip_eps: float = 0.1
    vf_coef: float = 1.0
    ent_coef: float = 0.0
    init_log_std: float = 0.0  # initial log std of the policy, in action units
    max_grad_norm: float = 0.0  # 0: no gradient clipping
    lam_max: float = 10.0
    lam_c: float = 0.2
    lam_warmup: float = 10.0
    warmup_episodes: int = 50
    lam_floor: float = 0.0
    lam_floor_episodes: int = 0
    lam_schedule: str = "per_step"  # per_step only (episode_mean: DDPG)


@dataclasses.dataclass(frozen=True)
class TRPOConfig:
    """TRPO (reference settings of the cartpole TRPO script as defaults)."""

    hidden: tuple = (32, 32)
    value_hidden: tuple = (64, 64)
    activation: str = "relu"
    n_envs: int = 40
    minibatch_size: int = 64  # value-function minibatches
    epochs: int = 5  # value-function passes per iteration
    normalize_obs: bool = False
    reward_scaling: bool = False
    cg_iters: int = 10
    backtrack_iters: int = 18
    gamma: float = 0.995
    gae_lambda: float = 0.98
    max_kl: float = 0.006
    cg_damping: float = 0.1
    backtrack_coef: float = 0.5
    vf_lr: float = 1e-3
    init_log_std: float = 0.0
    lam_max: float = 8.0
    lam_c: float = 0.2
    lam_warmup: float = 10.0
    warmup_episodes: int = 100
    lam_floor: float = 0.0
    lam_floor_episodes: int = 0
    lam_schedule: str = "per_step"  # per_step only (episode_mean: DDPG)


@dataclasses.dataclass(frozen=True)
class Config:
    """The whole YAML file: ``algo`` (ddpg | ppo | trpo) and one dataclass per section.

    Built and validated by :func:`load` / :func:`from_dict`; a run uses the ``algo``'s own
    learner section (:attr:`learner`). Each section's class says where its fields are
    explained.
    """

    algo: str = "ddpg"
    env: EnvConfig = dataclasses.field(default_factory=EnvConfig)
    prior: PriorConfig = dataclasses.field(default_factory=PriorConfig)
    sweep: SweepConfig = dataclasses.field(default_factory=SweepConfig)
    ddpg: DDPGConfig = dataclasses.field(default_factory=DDPGConfig)
    ppo: PPOConfig = dataclasses.field(default_factory=PPOConfig)
    trpo: TRPOConfig = dataclasses.field(default_factory=TRPOConfig)

    @property
    def learner(self):
        """The section of the configured learner (``cfg.ddpg``, ``cfg.ppo`` or ``cfg.trpo``)."""
        return getattr(self, self.algo)


ALGOS = ("ddpg", "ppo", "trpo")
ON_POLICY = ("ppo", "trpo")
TRAIN_ON = ("u_rl", "executed")
TIME_LIMITS = ("bootstrap", "terminal")
NOISE_RESETS = ("episode", "never")
TRAIN_STARTS = ("batch", "more_than_batch")
LAM_SCHEDULES = ("per_step", "episode_mean")
TRACKERS = ("tensorboard", "mlflow", "wandb")


def _coerce(value: Any, annotation: Any, field: str) -> Any:
    """Convert a YAML value to the field's type, or raise naming the field."""
    if annotation in (int, "int"):
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ConfigError(f"{field}: expected an integer, got {value!r}")
        return value
    if annotation in (float, "float"):
        if isinstance(value, bool):
            raise ConfigError(f"{field}: expected a number, got {value!r}")
        try:
            v = float(value)  # YAML reads "1e-4" as a string
        except (TypeError, ValueError):
            raise ConfigError(f"{field}: expected a number, got {value!r}") from None
        if not math.isfinite(v):
            raise ConfigError(f"{field}: expected a finite number, got {value!r}")
        return v
    if annotation in (bool, "bool"):
        if not isinstance(value, bool):
            raise ConfigError(f"{field}: expected true or false, got {value!r}")
        return value
    if annotation in (str, "str"):
        if not isinstance(value, str):
            raise ConfigError(f"{field}: expected a string, got {value!r}")
        return value
    if annotation in (tuple, "tuple"):
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{field}: expected a list, got {value!r}")
        return tuple(value)
    if annotation in (dict, "dict"):
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise ConfigError(f"{field}: expected a mapping, got {value!r}")
        return dict(value)
    raise TypeError(f"unsupported annotation {annotation!r} for {field}")


def _build(cls: type, data: Any, prefix: str) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'}: expected a mapping, got {data!r}")
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        where = prefix or "top level"
        raise ConfigError(
            f"unknown key(s) {unknown} in {where}; expected some of {sorted(fields)}"
        )
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name, value in data.items():
        field = f"{prefix}.{name}" if prefix else name
        hint = hints[name]
        if dataclasses.is_dataclass(hint):
            kwargs[name] = _build(hint, value, field)
        else:
            kwargs[name] = _coerce(value, hint, field)
    return cls(**kwargs)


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


def _positive(value: float, field: str, *, allow_zero: bool = False) -> None:
    if value < 0 or (value == 0 and not allow_zero):
        op = ">= 0" if allow_zero else "> 0"
        raise ConfigError(f"{field}: expected a value {op}, got {value}")


def validate(cfg: Config) -> Config:
    """Check ranges and choices of a built config; returns it unchanged."""
    if cfg.algo not in ALGOS:
        raise ConfigError(f"algo: expected one of {list(ALGOS)}, got {cfg.algo!r}")
    _check_prior_kind(cfg.env.name, cfg.prior.kind)
    s = cfg.sweep
    for name in ("seeds", "episodes", "chunk_episodes"):
        _positive(getattr(s, name), f"sweep.{name}")
    for name in ("eval_every", "host_devices", "seed", "checkpoint_every", "checkpoint_minutes"):
        _positive(getattr(s, name), f"sweep.{name}", allow_zero=True)
    _positive(s.keep_checkpoints, "sweep.keep_checkpoints")
    lams = []
    for i, lam in enumerate(s.lams):
        v = _coerce(lam, float, f"sweep.lams[{i}]")
        _positive(v, f"sweep.lams[{i}]", allow_zero=True)
        lams.append(v)
    if len(set(lams)) != len(lams):
        raise ConfigError(f"sweep.lams: values must be distinct, got {lams}")
    bad = [x for x in s.log if x not in TRACKERS]
    if bad or len(set(s.log)) != len(s.log):
        raise ConfigError(f"sweep.log: expected distinct names out of {list(TRACKERS)}, got"
                          f" {list(s.log)}")
    if not lams and not s.adaptive:
        raise ConfigError("sweep: no variant to run (sweep.lams is empty and sweep.adaptive false)")
    d = cfg.ddpg
    if len(d.hidden) != 2 or any(not isinstance(h, int) or h <= 0 for h in d.hidden):
        raise ConfigError(f"ddpg.hidden: expected two positive integers, got {list(d.hidden)}")
    for name in ("buffer_size", "batch_size", "actor_lr", "critic_lr", "tau", "noise_dt"):
        _positive(getattr(d, name), f"ddpg.{name}")
    for name in ("noise_sigma", "noise_theta", "lam_max", "lam_c", "lam_warmup", "warmup_episodes",
                 "lam_floor", "lam_floor_episodes"):
        _positive(getattr(d, name), f"ddpg.{name}", allow_zero=True)
    for name, choices in (("time_limit", TIME_LIMITS), ("noise_reset", NOISE_RESETS),
                          ("train_start", TRAIN_STARTS), ("lam_schedule", LAM_SCHEDULES)):
        if getattr(d, name) not in choices:
            raise ConfigError(f"ddpg.{name}: expected one of {list(choices)},"
                              f" got {getattr(d, name)!r}")
    if not 0 <= d.gamma <= 1:
        raise ConfigError(f"ddpg.gamma: expected a value in [0, 1], got {d.gamma}")
    if not 0 < d.tau <= 1:
        raise ConfigError(f"ddpg.tau: expected a value in (0, 1], got {d.tau}")
    if d.batch_size > d.buffer_size:
        raise ConfigError(
            f"ddpg.batch_size ({d.batch_size}) must not exceed ddpg.buffer_size ({d.buffer_size})"
        )
    if d.train_on not in TRAIN_ON:
        raise ConfigError(f"ddpg.train_on: expected one of {list(TRAIN_ON)}, got {d.train_on!r}")
    for algo in ON_POLICY:
        _validate_on_policy(getattr(cfg, algo), algo, s, active=cfg.algo == algo)
    axes = _validate_axes(cfg) if s.axes else {}
    return dataclasses.replace(cfg, sweep=dataclasses.replace(s, lams=tuple(lams), axes=axes))


AXIS_EXCLUDED = ("lam", "adaptive")  # set by the variants (sweep.lams, sweep.adaptive)


def axis_fields(algo: str) -> tuple[str, ...]:
    """The fields of ``algo``'s config section a ``sweep.axes`` key may name.

    The learner's traced ``HParams`` leaves that the config sets (``lam`` and
    ``adaptive`` come from the variants): changing them needs no new compilation.
    """
    from corerl_jax.learners import hparam_names, hparams_class

    section = {f.name for f in dataclasses.fields(typing.get_type_hints(Config)[algo])}
    return tuple(n for n in hparam_names(hparams_class(algo))
                 if n in section and n not in AXIS_EXCLUDED)


def _validate_axes(cfg: Config) -> dict[str, tuple]:
    """``sweep.axes`` checked and normalised: ``{KEY: (value, ...)}`` in the given order.

    Each KEY must be ``ALGO.FIELD`` with FIELD in :func:`axis_fields`, each value list
    non-empty and distinct, and the config with each value in place must validate: a bad
    value fails here, naming the key and the value, before anything is built. A
    ``prior.OPTION`` key takes numbers; its priors are built (and a value that cannot be
    built is refused) by ``sweep.make_priors``, still before compiling.
    """
    if not isinstance(cfg.sweep.axes, dict):
        raise ConfigError(f"sweep.axes: expected a mapping KEY: [values], got {cfg.sweep.axes!r}")
    allowed = axis_fields(cfg.algo)
    out: dict[str, tuple] = {}
    hints = typing.get_type_hints(type(cfg.learner))
    for key, values in cfg.sweep.axes.items():
        section, _, name = str(key).partition(".")
        is_prior = section == "prior" and name.isidentifier()
        if not is_prior and (section != cfg.algo or name not in allowed):
            raise ConfigError(f"sweep.axes: unknown key {key!r}; expected {cfg.algo}.FIELD with"
                              f" FIELD a traced hyperparameter of {cfg.algo}: {list(allowed)},"
                              " or prior.OPTION (a numeric option of the prior, e.g."
                              " prior.model_error)")
        field = f"sweep.axes.{key}"
        if not isinstance(values, list | tuple) or not values:
            raise ConfigError(f"{field}: expected a non-empty list of values, got {values!r}")
        # a CLI value is text: read it as YAML does ("5" -> 5; "1e-3" stays text, a float)
        values = [yaml.safe_load(v) if isinstance(v, str) else v for v in values]
        hint = float if is_prior else hints[name]
        coerced = tuple(_coerce(v, hint, f"{field}[{i}]") for i, v in enumerate(values))
        if len(set(coerced)) != len(coerced):
            raise ConfigError(f"{field}: values must be distinct, got {list(coerced)}")
        if is_prior:  # built per value (and checked) by sweep.make_priors, before compiling
            out[str(key)] = coerced
            continue
        for v in coerced:
            learner = dataclasses.replace(cfg.learner, **{name: v})
            trial = dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, axes={}),
                                        **{cfg.algo: learner})
            try:
                validate(trial)
            except ConfigError as e:
                raise ConfigError(f"{field}: value {v!r} is not valid: {e}") from None
        out[str(key)] = coerced
    return out


def _validate_on_policy(c, algo: str, s: SweepConfig, *, active: bool) -> None:
    for name in ("hidden", "value_hidden"):
        h = getattr(c, name)
        if len(h) != 2 or any(not isinstance(x, int) or x <= 0 for x in h):
            raise ConfigError(f"{algo}.{name}: expected two positive integers, got {list(h)}")
    if c.activation not in ("tanh", "relu"):
        raise ConfigError(f"{algo}.activation: expected 'tanh' or 'relu', got {c.activation!r}")
    for name in ("n_envs", "minibatch_size", "epochs"):
        _positive(getattr(c, name), f"{algo}.{name}")
    for name in ("gamma", "gae_lambda"):
        if not 0 <= getattr(c, name) <= 1:
            raise ConfigError(f"{algo}.{name}: expected a value in [0, 1], got {getattr(c, name)}")
    for name in ("lam_max", "lam_c", "lam_warmup", "warmup_episodes", "lam_floor",
                 "lam_floor_episodes"):
        _positive(getattr(c, name), f"{algo}.{name}", allow_zero=True)
    if c.lam_schedule != "per_step":
        raise ConfigError(f"{algo}.lam_schedule: expected 'per_step' ('episode_mean' is"
                          f" implemented for ddpg only), got {c.lam_schedule!r}")
    if algo == "ppo":
        for name in ("lr", "clip_eps"):
            _positive(getattr(c, name), f"ppo.{name}")
        for name in ("vf_coef", "ent_coef", "max_grad_norm"):
            _positive(getattr(c, name), f"ppo.{name}", allow_zero=True)
    else:
        for name in ("max_kl", "vf_lr", "cg_iters", "backtrack_iters"):
            _positive(getattr(c, name), f"trpo.{name}")
        _positive(c.cg_damping, "trpo.cg_damping", allow_zero=True)
        if not 0 < c.backtrack_coef < 1:
            raise ConfigError(f"trpo.backtrack_coef: expected a value in (0, 1), got"
                              f" {c.backtrack_coef}")
    if active:  # an iteration is n_envs whole episodes
        for name in ("episodes", "chunk_episodes"):
            if getattr(s, name) % c.n_envs:
                raise ConfigError(
                    f"sweep.{name}: expected a multiple of {algo}.n_envs ({c.n_envs}): each"
                    f" {algo} iteration trains on n_envs whole episodes; got {getattr(s, name)}")


def from_dict(data: dict) -> Config:
    """Build and validate a config from a (YAML-loaded) mapping."""
    return validate(_build(Config, data, ""))


def load(path: str | Path) -> Config:
    """Read a YAML config file; errors name the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    try:
        return from_dict(data or {})
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def to_dict(cfg: Config) -> dict:
    """Plain, JSON-ready mapping of a config (tuples as lists)."""

    def convert(x: Any) -> Any:
        if dataclasses.is_dataclass(x):
            return {f.name: convert(getattr(x, f.name)) for f in dataclasses.fields(x)}
        if isinstance(x, tuple | list):
            return [convert(v) for v in x]
        if isinstance(x, dict):
            return {k: convert(v) for k, v in x.items()}
        return x

    return convert(cfg)

