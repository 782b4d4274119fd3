"""Sweep configuration: YAML -> frozen dataclasses and structs, validated before anything runs.

Unknown keys, wrong types and bad values raise :class:`ConfigError` naming the field.
Nothing is mutated after loading. Imports no jax: the launcher reads configs before it
sets the host devices.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import os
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
    """The ``env:`` section: ``envs_jax.make(name, **params)``'s arguments (see docs/configs.md)."""

    name: str = "cartpole"
    # Keyword arguments of envs_jax.make: the TRUE system's physical constants
    # ({masspole: 0.2}) and the env's options (car_following: data, follower,
    # random_push; racecar: track, max_seconds).
    params: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class PriorConfig:
    """The ``prior:`` section: a kind the env accepts or ``module:factory``, and its options."""

    # cartpole: hinf | lqr; car_following: bang_bang | pd; racecar: pid; any env:
    # lqr_from_sim | hinf_from_sim (corerl_jax.priors.from_sim) or a factory "module:function"
    kind: str = "hinf"
    # Extra keyword arguments of the env's prior factory (e.g. the cartpole's model_error).
    options: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """The ``sweep:`` section: the grid (seeds x lambdas, adaptive) and how it runs."""

    seeds: int = 6  # runs per variant; run i of every variant shares its random keys
    seed: int = 0  # base seed of the whole sweep
    lams: tuple = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0)  # fixed-lambda variants
    adaptive: bool = True  # also run the adaptive-lambda variant (the paper's rule)
    # Adaptive rules, one variant each (paper, scaled, certified, or "module:attribute");
    # when given, they replace `adaptive` (adaptive: true means rules: [paper])
    rules: tuple = ()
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
    """The whole YAML file: ``algo`` (ddpg | td3 | sac | ppo | trpo) and one object per section."""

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
    """The struct of ``algo``'s section, imported on first use (it imports jax)."""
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
    """A learner struct's (or mixing's) own fields as a mapping, without ``mixing``."""
    return {f.name: getattr(section, f.name) for f in dataclasses.fields(section)
            if f.name != "mixing"}


def _mixing(data: Any) -> Mixing:
    """The ``mixing:`` section (``lam``/``adaptive`` are the variants')."""
    from corerl_jax.mixing import SET_BY_VARIANT, Mixing

    for name in SET_BY_VARIANT:
        if isinstance(data, dict) and name in data:
            raise ConfigError(f"mixing.{name}: set by the sweep's variants; write sweep.lams"
                              " and sweep.adaptive instead")
    if data is not None and not isinstance(data, dict):
        raise ConfigError(f"mixing: expected a mapping, got {data!r}")
    return Mixing.create(**(data or {}))


def _learner(algo: str, data: Any, mixing: Mixing):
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
    """The env's registry must accept ``kind``; import paths are checked when built."""
    import envs_jax

    if envs_jax.is_import_path(env_name) or env_name not in envs_jax.names():
        return
    try:
        envs_jax.check_prior_kind(env_name, kind)
    except ValueError as e:
        raise ConfigError(str(e)) from None


def validate(cfg: Config) -> Config:
    """Check a built config (learner sections by their ``create`` again); returns it normalised."""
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
    rules = _validate_rules(s.rules)
    if not lams and not s.adaptive and not rules:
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
    if (cfg.algo == "td3" and cfg.td3.delay_clock == "steps"
            and "td3.policy_delay" in axes):
        raise ConfigError("sweep.axes: td3.policy_delay cannot be an axis with"
                          " td3.delay_clock: steps (one delay for the whole grid); use"
                          " delay_clock: updates to sweep it")
    return dataclasses.replace(cfg, sweep=dataclasses.replace(s, lams=tuple(lams), axes=axes,
                                                              rules=rules))


def _validate_rules(specs) -> tuple[str, ...]:
    """``sweep.rules`` as a tuple of distinct rule names (each one importable)."""
    from corerl_jax.mixing import rules as rules_lib

    if isinstance(specs, str):
        specs = [specs]
    if not isinstance(specs, list | tuple):
        raise ConfigError(f"sweep.rules: expected a list of rule names, got {specs!r}")
    out = tuple(str(x) for x in specs)
    names = [rules_lib.get(x).name for x in out]
    if len(set(names)) != len(names):
        raise ConfigError(f"sweep.rules: rules must be distinct, got {list(out)}")
    return out


def _rule_fields() -> dict[str, tuple[str, ...]]:
    """The traced float constants of each registered rule, ``{rule: (field, ...)}``."""
    from corerl_jax.mixing import rules as rules_lib

    out = {}
    for name in rules_lib.names():
        c = rules_lib.build_constants(name, {})[1]
        out[name] = tuple(n for n in fields.traced_names(type(c))
                          if isinstance(getattr(c, n), float | int))
    return out


def axis_keys(algo: str) -> tuple[str, ...]:
    """The traced ``{algo}.FIELD``, ``mixing.FIELD`` and ``mixing.RULE.FIELD`` keys a
    ``sweep.axes`` entry may name (a rule's constants: ``mixing.scaled.C``)."""
    from corerl_jax.mixing import SET_BY_VARIANT, Mixing

    own = [f"{algo}.{n}" for n in fields.traced_names(config_class(algo)) if n != "mixing"]
    mix = [f"mixing.{n}" for n in Mixing.traced_names() if n not in SET_BY_VARIANT]
    rule = [f"mixing.{r}.{n}" for r, names in _rule_fields().items() for n in names
            if not (r == "certified" and n == "floor")]
    return (*own, *mix, *rule)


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
    if section == "mixing" and "." in name:  # a rule's constant: mixing.scaled.C
        from corerl_jax.mixing import freeze

        rule, _, field = name.partition(".")
        sections = cfg.mixing.rule_sections()
        sections[rule] = {**sections.get(rule, {}), field: value}
        mixing = cfg.mixing.replace(sections=freeze(sections))
        return dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, axes={}),
                                   mixing=mixing)
    target = cfg.mixing if section == "mixing" else getattr(cfg, section)
    return dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, axes={}),
                               **{section: target.replace(**{name: value})})


def _validate_axes(cfg: Config) -> dict[str, tuple]:
    """``sweep.axes`` as ``{KEY: (value, ...)}``; each value validated in place, naming it."""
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
        hint = float if section == "prior" or "." in name else typing.get_type_hints(cls)[name]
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
    :func:`find_file`; an existing path wins); errors name the file and the field."""
    path = find_file(path)
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: not valid YAML: {e}") from None
    try:
        return from_dict(data or {})
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}") from None


def to_dict(cfg: Config) -> dict:
    """JSON-ready mapping of a config as its YAML has it (mixing once, no variants' λ)."""
    from corerl_jax.mixing import SET_BY_VARIANT, Mixing

    def convert(x: Any) -> Any:
        if isinstance(x, Mixing):  # a rule's constants as its own mapping (mixing.scaled)
            return {**{k: convert(v) for k, v in section_dict(x).items()
                       if k not in (*SET_BY_VARIANT, "sections", "rules")},
                    **x.rule_sections()}
        if dataclasses.is_dataclass(x):
            return {f.name: convert(getattr(x, f.name)) for f in dataclasses.fields(x)
                    if not (f.name == "mixing" and x is not cfg)}
        if isinstance(x, tuple | list):
            return [convert(v) for v in x]
        if isinstance(x, dict):
            return {k: convert(v) for k, v in x.items()}
        return x

    return convert(cfg)


# Packaged configs by name: the YAML files of the repository's ``configs/``, shipped in the
# wheel as ``corerl_jax/config_files/`` (copied there at build time, setup.py); a checkout or
# an editable install reads the repository's ``configs/``. A path that exists always wins.

PACKAGED_DIR = "config_files"  # inside the installed package (setup.py copies configs/ there)
OPENACC_ENV = "CORERL_JAX_OPENACC_DIR"  # envs_jax.car_data reads it; named here for messages
BUILT_IN_TRACKS = ("speedway", "short")  # envs_jax.track.TRACK_NAMES less the TORCS ones


def packaged_dir() -> Path:
    """The folder of the packaged configs: the wheel's copy, else the checkout's configs/."""
    packaged = importlib.resources.files("corerl_jax") / PACKAGED_DIR
    if packaged.is_dir():
        return Path(str(packaged))
    return Path(__file__).resolve().parents[1] / "configs"


def packaged_names() -> list[str]:
    """Every packaged config's name, sorted (empty when no folder is found)."""
    folder = packaged_dir()
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def find_file(config: str | os.PathLike) -> Path:
    """The file of ``config``: an existing path as it is, else the packaged config of that
    name; a ``ConfigError`` naming both places when neither holds it."""
    path = Path(config)
    if path.is_file():
        return path
    name = path.name.removesuffix(".yaml")
    if path.name == str(config) and name in packaged_names():  # a bare name, no folder part
        return packaged_dir() / f"{name}.yaml"
    known = packaged_names()
    close = [n for n in known if name and (name in n or n in name)][:5]
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise ConfigError(f"config file not found: {config} (not a file, nor one of the"
                      f" {len(known)} packaged configs: corerl-sweep --list-configs){hint}")


def purpose(text: str) -> str:
    """The one-line purpose of a config: the first sentence of its opening comment.

    The sentence ends at the first ``: ``, ``; `` or ``. `` outside parentheses, so that
    "CPU default of the car-following study (minutes on 2 cores): ..." gives the part
    before the colon.
    """
    lines = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    para = " ".join(lines).strip()
    depth = 0
    for i, ch in enumerate(para):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth == 0 and ch in ":;." and para[i + 1:i + 2] in (" ", ""):
            return para[:i]
    return para


def data_needs(data: dict) -> list[str]:
    """What a config (its YAML mapping) needs from outside the package: one line each.

    Car-following traffic recorded in OpenACC or ``.mat`` files, and TORCS tracks read
    from TORCS' own data; a sweep refuses in one line when they are missing.
    """
    env = data.get("env") or {}
    params = env.get("params") or {}
    needs = []
    kind = str(params.get("data", "generated")).partition(":")[0]
    if env.get("name") == "car_following" and kind in ("openacc", "mat"):
        needs.append(f"recorded traffic ({kind} files): set env.params.data_path, or"
                     f" {OPENACC_ENV} for OpenACC, to their folder (docs/car_following.md)")
    track = params.get("track")
    if env.get("name") == "racecar" and track is not None and track not in BUILT_IN_TRACKS:
        needs.append(f"the TORCS track {track}: install torcs-data or set TORCS_DATA_DIR"
                     " (docs/torcs.md)")
    return needs


def packaged_listing() -> str:
    """``corerl-sweep --list-configs``: one line per packaged config, name and purpose."""
    rows = []
    for name in packaged_names():
        text = (packaged_dir() / f"{name}.yaml").read_text()
        mark = " [needs data]" if data_needs(yaml.safe_load(text) or {}) else ""
        rows.append((name, purpose(text) + mark))
    width = max((len(n) for n, _ in rows), default=0)
    return "".join(f"{n:<{width}}  {p}\n" for n, p in rows)


def show_packaged(config: str) -> tuple[str, list[str]]:
    """``--show-config``: the config's text, unchanged (to copy and edit), and its needs."""
    text = find_file(config).read_text()
    return text, data_needs(yaml.safe_load(text) or {})
