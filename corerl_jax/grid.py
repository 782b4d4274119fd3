"""The sweep grid: axis points x variants (:mod:`corerl_jax.variants`) x seeds, one flat axis.

An axis point is one combination of the ``sweep.axes`` values (their product, the last
key varying fastest; one empty point without axes). Run ``g = (k * V + v) * S + s`` is
point ``k``, variant ``v``, seed index ``s``. Runs with the same seed index share their
random key across variants and axis points (common random numbers): same initial
networks, same initial states per episode, same noise draws, so differences between
lambdas or hyperparameter values are paired, not confounded with seed luck.
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.config import Config
from corerl_jax.fields import traced_names
from corerl_jax.mixing import Mixing, RuleSet, freeze
from corerl_jax.mixing import rules as rules_lib
from corerl_jax.variants import PAPER, Variant


def _fmt(x: float) -> str:
    return f"{x:g}"


def rule_specs(cfg: Config) -> tuple[str, ...]:
    """The adaptive rules of the grid, as named: ``sweep.rules``, else ``(paper,)`` when
    ``sweep.adaptive`` (its meaning before rules were objects), else none."""
    if cfg.sweep.rules:
        return tuple(cfg.sweep.rules)
    return (PAPER,) if cfg.sweep.adaptive else ()


def variants(cfg: Config) -> list[Variant]:
    """Fixed-lambda variants in config order, then one adaptive variant per rule
    (:func:`rule_specs`): ``adaptive`` for the paper's, ``adaptive_<rule>`` for another."""
    out = [Variant.fixed(lam) for lam in cfg.sweep.lams]
    out += [Variant.adaptive(cfg.mixing.lam_max, rules_lib.get(spec).name)
            for spec in rule_specs(cfg)]
    return out


def rule_axes(point: dict) -> dict[str, dict]:
    """The ``mixing.<rule>.<field>`` values of an axis point, ``{rule: {field: value}}``."""
    out: dict[str, dict] = {}
    for key, value in point.items():
        section, _, rest = key.partition(".")
        rule, _, name = rest.partition(".")
        if section == "mixing" and name:
            out.setdefault(rule, {})[name] = value
    return out


def default_context(cfg: Config):
    """What a rule's ``prepare`` gets in a sweep: the config and the robust certifier
    (:func:`corerl_jax.stability.floor.certified_floor`)."""
    from corerl_jax.stability.floor import certified_floor

    return rules_lib.PrepareContext(
        cfg, certify=lambda ladder, safe: certified_floor(cfg, ladder, safe))


_PREPARED: dict = {}  # (rule, sections, config) -> constants: prepare runs once per sweep


def rule_constants(cfg: Config, spec: str, point: dict, context=None):
    """``(rule, constants)`` of ``spec`` at an axis point: the ``mixing.<rule>:`` section
    with the point's ``mixing.<rule>.*`` values, then the rule's ``prepare`` (once per
    distinct input; ``context`` defaults to :func:`default_context`)."""
    sections = cfg.mixing.rule_sections()
    for rule, values in rule_axes(point).items():
        sections[rule] = {**sections.get(rule, {}), **values}
    rule, c = rules_lib.build_constants(spec, sections)
    prepare = getattr(rule, "prepare", None)
    if prepare is None:
        return rule, c
    key = (spec, freeze(sections), repr(cfg.env), repr(cfg.prior))
    if key not in _PREPARED:
        ctx = context if context is not None else default_context(cfg)
        _PREPARED[key] = prepare(c, ctx)
    return rule, _PREPARED[key]


def _rule_set(cfg, vs, points, context):
    """The :class:`~corerl_jax.mixing.RuleSet` of the grid, leaves ``[K * V * S]``, or None
    for the paper's rule alone (or no adaptive variant): today's program."""
    specs = rule_specs(cfg)
    if specs in ((), (PAPER,)):
        return None
    names = [rules_lib.get(s).name for s in specs]
    per_run, index = [], []
    rules = None
    for point in points:
        built = [rule_constants(cfg, s, point, context) for s in specs]
        rules = tuple(r for r, _ in built)
        for v in vs:
            i = names.index(v.rule) if v.is_adaptive else 0
            per_run += [tuple(c for _, c in built)] * cfg.sweep.seeds
            index += [i] * cfg.sweep.seeds
    constants = jax.tree.map(lambda *xs: np.asarray(xs, np.float32), *per_run)
    return RuleSet(rules=rules, constants=constants,
                   index=np.asarray(index, np.int32) if len(specs) > 1 else None)


def axis_points(cfg: Config) -> list[dict[str, float]]:
    """The grid's axis points: every combination of ``sweep.axes`` values, ``{KEY: value}``.

    In key order with the last key varying fastest; ``[{}]`` (one point) without axes.
    """
    axes = cfg.sweep.axes
    return [dict(zip(axes, combo, strict=True)) for combo in itertools.product(*axes.values())]


def n_cells(cfg: Config, vs: list[Variant]) -> int:
    """Grid cells (axis points x variants); runs are ``n_cells * seeds``."""
    return len(axis_points(cfg)) * len(vs)


def point_label(point: dict[str, float]) -> str:
    """``ddpg.actor_lr=0.0001, ddpg.tau=0.01`` (empty without axes)."""
    return ", ".join(f"{k}={_fmt(v)}" for k, v in point.items())


def _column(values: list) -> np.ndarray:
    """One traced field over the runs: bool for a flag, else float32."""
    return np.asarray(values, bool if isinstance(values[0], bool) else np.float32)


def hparams(cfg: Config, vs: list[Variant], points: list[dict[str, float]] | None = None,
            context=None):
    """The learner's struct (``cfg.learner``) with NumPy leaves ``[K * V * S]`` (point-major).

    Built on the host (no jax op), so nothing but the sweep's programs compiles. Values
    come from the learner's section and the shared ``mixing`` section, an axis point's
    values (``{"ddpg.actor_lr": 1e-3}``, ``{"mixing.lam_max": 9.0}``) replacing theirs;
    each variant sets its :meth:`~corerl_jax.variants.Variant.traced_flags`. ``points``
    defaults to :func:`axis_points`; static fields are the config's. With rules other than
    the paper's alone, ``mixing.rules`` is their :class:`~corerl_jax.mixing.RuleSet` (each
    run's rule index and constants; ``context``, a
    :class:`~corerl_jax.mixing.rules.PrepareContext`, is what their ``prepare`` gets).
    """
    base = cfg.learner
    own = [n for n in traced_names(type(base)) if n != "mixing"]
    mixed = list(Mixing.traced_names())
    columns: dict[str, list] = {f"{cfg.algo}.{n}": [] for n in own}
    columns.update({f"mixing.{n}": [] for n in mixed})
    points = axis_points(cfg) if points is None else points
    for point in points:
        row = {**{f"{cfg.algo}.{n}": getattr(base, n) for n in own},
               **{f"mixing.{n}": getattr(base.mixing, n) for n in mixed},
               **{k: v for k, v in point.items() if k.count(".") == 1}}
        for v in vs:
            row.update(v.traced_flags())
            for key, column in columns.items():
                column.extend([row[key]] * cfg.sweep.seeds)
    stacked = {k: _column(v) for k, v in columns.items()}
    mixing = base.mixing.replace(**{n: stacked[f"mixing.{n}"] for n in mixed},
                                 rules=_rule_set(cfg, vs, points, context))
    return base.replace(mixing=mixing, **{n: stacked[f"{cfg.algo}.{n}"] for n in own})


def seed_indices(cfg: Config, n_cells: int) -> np.ndarray:
    """Seed index of every run, ``[C * S]`` int32: ``[0..S-1]`` repeated per grid cell."""
    return np.tile(np.arange(cfg.sweep.seeds, dtype=np.int32), n_cells)


def run_key(base_seed, seed_index) -> jax.Array:
    """The random key of a run: depends on the seed index only, never on the variant."""
    return jax.random.fold_in(jax.random.PRNGKey(base_seed), seed_index)


def keys(cfg: Config, n_cells: int) -> jax.Array:
    """Run keys ``[C * S]`` (for direct use; the sweep derives them inside its program)."""
    idx = jnp.asarray(seed_indices(cfg, n_cells))
    return jax.vmap(run_key, in_axes=(None, 0))(cfg.sweep.seed, idx)


def pad(tree, n_total: int):
    """Pad the leading (grid) axis of NumPy leaves to ``n_total`` (repeat the last run)."""

    def pad_leaf(x):
        x = np.asarray(x)
        if x.shape[0] == n_total:
            return x
        return np.concatenate([x, np.repeat(x[-1:], n_total - x.shape[0], axis=0)], axis=0)

    return jax.tree.map(pad_leaf, tree)


def prior_keys(cfg: Config) -> list[str]:
    """The ``prior.*`` axes of ``cfg`` (their priors are data, one per axis point)."""
    return [k for k in cfg.sweep.axes if k.startswith("prior.")]


def per_run(trees: list, cells_per_point: int, seeds: int):
    """One tree per axis point -> one stacked tree ``[K * V * S, ...]`` in run order."""
    runs = [t for t in trees for _ in range(cells_per_point * seeds)]
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *runs)
