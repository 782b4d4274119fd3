"""The sweep grid: variants (fixed lambdas, adaptive) x seeds, flattened to one axis.

Run ``g = v * S + s`` is variant ``v`` with seed index ``s``. Runs with the same seed
index share their random key across variants (common random numbers): same initial
networks, same initial states per episode, same noise draws, so differences between
lambdas are paired, not confounded with seed luck.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from corerl_jax.config import Config
from corerl_jax.learners import hparam_names, hparams_class
from corerl_jax.mixing import BOOL_FIELDS


@dataclasses.dataclass(frozen=True)
class Variant:
    """One variant of the grid (a fixed lambda, or adaptive); each runs ``S`` seeds.

    ``label`` names it in results.csv and the figures (``"lam=4"``, ``"adaptive"``).
    """

    label: str  # "lam=4" or "adaptive"
    lam_mode: str  # fixed | adaptive
    lam: float  # fixed weight (NaN for adaptive)
    lam_max: float  # NaN for fixed


def _fmt(x: float) -> str:
    return f"{x:g}"


def variants(cfg: Config) -> list[Variant]:
    """Fixed-lambda variants in config order, then the adaptive one if enabled."""
    out = [Variant(f"lam={_fmt(lam)}", "fixed", lam, float("nan")) for lam in cfg.sweep.lams]
    if cfg.sweep.adaptive:
        out.append(Variant("adaptive", "adaptive", float("nan"), cfg.learner.lam_max))
    return out


def hparams(cfg: Config, vs: list[Variant]):
    """The learner's stacked ``HParams`` with NumPy leaves ``[V * S]`` (variant-major).

    Built on the host (no jax op), so nothing but the sweep's programs compiles. Values
    come from the learner's config section (``cfg.ddpg``, ``cfg.ppo``, ``cfg.trpo``).
    """
    HParams = hparams_class(cfg.algo)
    HPARAM_NAMES = hparam_names(HParams)
    d = cfg.learner
    seeds = cfg.sweep.seeds
    shared = {name: getattr(d, name) for name in HPARAM_NAMES if hasattr(d, name)}
    columns: dict[str, list[float]] = {name: [] for name in HPARAM_NAMES}
    for v in vs:
        row = dict(shared)
        row["adaptive"] = v.lam_mode == "adaptive"
        row["lam"] = 0.0 if v.lam_mode == "adaptive" else v.lam
        for name in HPARAM_NAMES:
            columns[name].extend([row[name] if name in BOOL_FIELDS else float(row[name])]
                                 * seeds)
    return HParams(**{k: np.asarray(v, bool if k in BOOL_FIELDS else np.float32)
                      for k, v in columns.items()})


def seed_indices(cfg: Config, n_variants: int) -> np.ndarray:
    """Seed index of every run, ``[V * S]`` int32: ``[0..S-1]`` repeated per variant."""
    return np.tile(np.arange(cfg.sweep.seeds, dtype=np.int32), n_variants)


def run_key(base_seed, seed_index) -> jax.Array:
    """The random key of a run: depends on the seed index only, never on the variant."""
    return jax.random.fold_in(jax.random.PRNGKey(base_seed), seed_index)


def keys(cfg: Config, n_variants: int) -> jax.Array:
    """Run keys ``[V * S]`` (for direct use; the sweep derives them inside its program)."""
    idx = jnp.asarray(seed_indices(cfg, n_variants))
    return jax.vmap(run_key, in_axes=(None, 0))(cfg.sweep.seed, idx)


def pad(tree, n_total: int):
    """Pad the leading (grid) axis of NumPy leaves to ``n_total`` (repeat the last run)."""

    def pad_leaf(x):
        x = np.asarray(x)
        if x.shape[0] == n_total:
            return x
        return np.concatenate([x, np.repeat(x[-1:], n_total - x.shape[0], axis=0)], axis=0)

    return jax.tree.map(pad_leaf, tree)
