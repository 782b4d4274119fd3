"""The rows of results.csv as columns: what the final file and the live one both write."""

from __future__ import annotations

from typing import Any

import numpy as np


def result_columns(out: Any, first_episode: int = 0) -> dict[str, list | np.ndarray]:
    """The rows of results.csv, one per (axis point, variant, seed, episode), as columns.

    ``out``: a :class:`~corerl_jax.sweep.runner.SweepOutput`, or anything with its ``cfg``,
    ``variants``, ``points`` and ``metrics`` (a running sweep's new episodes).

    One column per axis, named as its key (``ddpg.actor_lr``), after the required ones;
    an adaptive row's ``lam_max`` is its point's (a ``mixing.lam_max`` axis) or the config's.
    ``out.metrics`` may hold episodes ``first_episode..`` only (a live sweep's new rows).
    """
    C, S, E = out.metrics["improvement"].shape
    n, V = C * S * E, len(out.variants)
    c_idx = np.repeat(np.arange(C), S * E)
    vs = [out.variants[i % V] for i in c_idx]
    points = [out.points[i // V] for i in c_idx]
    lam_max_key = "mixing.lam_max"
    cols: dict[str, list | np.ndarray] = {
        "algo": [out.cfg.algo] * n,
        "env": [out.cfg.env.name] * n,
        "variant": [v.name for v in vs],
        "lam_mode": [v.lam_mode for v in vs],
        "lam": np.array([v.lam for v in vs], np.float64),
        "lam_max": np.array([p.get(lam_max_key, v.lam_max) if v.is_adaptive
                             else v.lam_max for v, p in zip(vs, points, strict=True)],
                            np.float64),
        "seed": np.tile(np.repeat(np.arange(S), E), C),
        "episode": np.tile(np.arange(first_episode, first_episode + E), C * S),
    }
    for key in out.points[0]:
        cols[key] = np.array([p[key] for p in points], np.float64)
    for name, values in out.metrics.items():
        if values.ndim == 3:  # per-episode scalars; arrays (probe actions) go to probes.npz
            cols[name] = values.reshape(n).astype(np.float64)
    return cols
