"""Empirical check of Theorem 1: the mixed policy's variance scales by (1/(1+lam))^2.

``probes.npz`` holds the deterministic mixed action ``clip(mu(s)/(1+lam) + lam/(1+lam)
u_prior(s))`` at fixed probe states after every episode. The prior term is the same across
seeds, so the variance across seeds is ``Var(mu(s)) / (1+lam)^2`` if the RL policies
spread equally for every lambda; clipping, and policies that spread differently under
different lambdas, make the measured ratio to lambda = 0 differ.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure


def load_probes(results_dir: str | Path) -> dict[str, np.ndarray]:
    """``probes.npz`` of a sweep directory as a dict of NumPy arrays.

    Keys: ``probe_u_mix [V, S, E, P, A]``, ``probe_states [P, physical_state_size]``,
    ``variants [V]`` (labels) and ``lam [V]`` (NaN for adaptive).
    """
    path = Path(results_dir) / "probes.npz"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found (written by python -m corerl_jax.sweep)")
    with np.load(path) as data:
        return {k: data[k] for k in data.files}


def variance_across_seeds(probe_u_mix: np.ndarray, episodes: list[int]) -> np.ndarray:
    """``[V, len(episodes)]``: the variance across seeds of ``probe_u_mix [V, S, E, P, A]``
    at the episode indices ``episodes``, averaged over probe states and action dims."""
    x = probe_u_mix[:, :, episodes]  # [V, S, T, P, A]
    with warnings.catch_warnings():  # NaN for a variant whose every run diverged (named)
        warnings.simplefilter("ignore", RuntimeWarning)
        return np.nanmean(np.nanvar(x, axis=1), axis=(2, 3))


def training_points(n_episodes: int, n_points: int = 4) -> list[int]:
    """Evenly spaced episode indices, the last one the final episode."""
    return sorted({round(n_episodes * k / n_points) - 1 for k in range(1, n_points + 1)})


def scaling_table(probes: dict[str, np.ndarray], n_points: int = 4) -> dict:
    """Measured ``Var(lam)/Var(0)`` per fixed lambda and training point, and the prediction."""
    lam = probes["lam"].astype(float)
    fixed = np.flatnonzero(np.isfinite(lam))
    if not np.any(lam[fixed] == 0):
        raise ValueError("the Theorem 1 check needs a lambda = 0 variant in the sweep")
    n_ep = probes["probe_u_mix"].shape[2]
    eps = training_points(n_ep, n_points)
    var = variance_across_seeds(probes["probe_u_mix"][fixed], eps)  # [Vf, T]
    base = var[np.flatnonzero(lam[fixed] == 0)[0]]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = var / base
    return {
        "lams": lam[fixed].tolist(),
        "episodes": eps,
        "variance": var.tolist(),
        "ratio": ratio.tolist(),
        "predicted": (1.0 / (1.0 + lam[fixed]) ** 2).tolist(),
    }


def plot_variance_scaling(table: dict, path: str | Path) -> Path:
    """Measured variance ratio vs lambda at each training point, and (1/(1+lam))^2."""
    lams = np.asarray(table["lams"])
    order = np.argsort(lams)
    x = np.arange(len(lams))
    fig = Figure(figsize=(6.4, 4.2), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    ratio = np.asarray(table["ratio"])[order]
    for t, ep in enumerate(table["episodes"]):
        ax.plot(x, ratio[:, t], marker="o", label=f"measured, after episode {ep + 1}")
    ax.plot(x, np.asarray(table["predicted"])[order], "k--", lw=2,
            label=r"Theorem 1: $(1+\lambda)^{-2}$")
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{v:g}" for v in lams[order]])
    ax.set_xlabel(r"regularization weight $\lambda$")
    ax.set_ylabel(r"Var$_{seeds}$[u] / Var$_{seeds}$[u | $\lambda=0$]")
    ax.set_title("Variance of the mixed policy across seeds (probe states)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    return path
