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
from corerl_jax.mixing import Mixing
from corerl_jax.variants import Variant


def _fmt(x: float) -> str:
    return f"{x:g}"


def variants(cfg: Config) -> list[Variant]:
    """Fixed-lambda variants in config order, then the adaptive one if enabled."""
    out = [Variant.fixed(lam) for lam in cfg.sweep.lams]
    if cfg.sweep.adaptive:
        out.append(Variant.adaptive(cfg.mixing.lam_max))
    return out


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


def hparams(cfg: Config, vs: list[Variant], points: list[dict[str, float]] | None = None):
    """The learner's struct (``cfg.learner``) with NumPy leaves ``[K * V * S]`` (point-major).

    Built on the host (no jax op), so nothing but the sweep's programs compiles. Values
    come from the learner's section and the shared ``mixing`` section, an axis point's
    values (``{"ddpg.actor_lr": 1e-3}``, ``{"mixing.lam_max": 9.0}``) replacing theirs;
    each variant sets its :meth:`~corerl_jax.variants.Variant.traced_flags`. ``points``
    defaults to :func:`axis_points`; static fields are the config's.
    """
    base = cfg.learner
    own = [n for n in traced_names(type(base)) if n != "mixing"]
    mixed = list(Mixing.traced_names())
    columns: dict[str, list] = {f"{cfg.algo}.{n}": [] for n in own}
    columns.update({f"mixing.{n}": [] for n in mixed})
    for point in axis_points(cfg) if points is None else points:
        row = {**{f"{cfg.algo}.{n}": getattr(base, n) for n in own},
               **{f"mixing.{n}": getattr(base.mixing, n) for n in mixed}, **point}
        for v in vs:
            row.update(v.traced_flags())
            for key, column in columns.items():
                column.extend([row[key]] * cfg.sweep.seeds)
    stacked = {k: _column(v) for k, v in columns.items()}
    mixing = base.mixing.replace(**{n: stacked[f"mixing.{n}"] for n in mixed})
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
