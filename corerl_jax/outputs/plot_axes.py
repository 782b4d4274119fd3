"""Figures of a sweep with grid axes (``sweep.axes``): ``axis_<KEY>.png`` (final improvement
and all-episode spread against each axis, with 95 % bootstrap bands), ``heatmap_<KEY>.png``
with one axis (over fixed λ × KEY, and the recommended λ), and the Fig. 3 figures per axis
point, named with it (``improvement_ddpg.actor_lr=0.001.png``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from corerl_jax.outputs import stats
from corerl_jax.outputs.results import axis_columns, columns_as_arrays, format_number
from corerl_jax.variants import split

DPI = 100


def split_by_point(cols: Mapping[str, Sequence]) -> list[tuple[str, dict[str, np.ndarray]]]:
    """``[(suffix, rows of one axis point)]`` in order of appearance; suffix ``KEY=v,...``."""
    c = columns_as_arrays(cols)
    axes = axis_columns(c)
    points = list(dict.fromkeys(zip(*(c[a] for a in axes), strict=True)))
    out = []
    for p in points:
        mask = np.ones(len(c["variant"]), bool)
        for a, v in zip(axes, p, strict=True):
            mask &= c[a] == v
        suffix = ",".join(f"{a}={float(v):g}" for a, v in zip(axes, p, strict=True))
        out.append((suffix, {k: v[mask] for k, v in c.items()}))
    return out


def _series(records: Sequence[Mapping], key: str) -> dict[str, list[Mapping]]:
    """Records grouped by (variant, other axes' values), each sorted by ``key``."""
    groups: dict[str, list[Mapping]] = {}
    for r in records:
        others = ", ".join(f"{k}={r[k]:g}" for k in r if "." in k and k != key)
        groups.setdefault(str(r["variant"]) + (f" ({others})" if others else ""), []).append(r)
    return {k: sorted(v, key=lambda r: r[key]) for k, v in groups.items()}


def plot_axis(cols: Mapping[str, Sequence], key: str, path: str | Path,
              records: Sequence[Mapping] | None = None) -> Path:
    """``axis_<key>.png`` from :func:`corerl_jax.outputs.stats.cell_summary` ``records``
    (computed if not given); log x when every value is positive and they span > 10x."""
    recs = stats.cell_summary(cols) if records is None else records
    fig = Figure(figsize=(11.0, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax_perf, ax_var = fig.subplots(1, 2)
    xs = np.array([r[key] for r in recs], float)
    log = bool(xs.size and np.all(xs > 0) and xs.max() / xs.min() > 10)
    for label, series in _series(recs, key).items():
        x = np.array([r[key] for r in series], float)
        for ax, name in ((ax_perf, "final_mean"), (ax_var, "all_episode_std")):
            y = np.array([r[name] for r in series], float)
            lo = np.array([r[f"{name}_low"] for r in series], float)
            hi = np.array([r[f"{name}_high"] for r in series], float)
            (line,) = ax.plot(x, y, marker="o", linewidth=1.5, label=label)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.18, linewidth=0)
    ax_perf.axhline(0.0, color="black", linestyle=(0, (4, 3)), linewidth=1.0, label="prior")
    for ax in (ax_perf, ax_var):
        ax.set_xlabel(key)
        ax.grid(True, alpha=0.3, linewidth=0.6)
        if log:
            ax.set_xscale("log")
        ax.legend(fontsize=8, frameon=False, loc="best")
    ax_perf.set_ylabel("final reward improvement over prior")
    ax_perf.set_title("final improvement (mean, 95% bootstrap CI over seeds)", fontsize=10)
    ax_var.set_ylabel("std of improvement")
    ax_var.set_title("spread over all episodes (95% bootstrap CI)", fontsize=10)
    algo = str(columns_as_arrays(cols)["algo"][0]).upper() if recs else "?"
    fig.suptitle(f"{algo}: the grid axis {key}", fontsize=12)
    path = Path(path)
    fig.savefig(path, dpi=DPI)
    return path


def plot_heatmaps(records: Sequence[Mapping], key: str, path: str | Path) -> Path:
    """``heatmap_<key>.png`` of a one-axis sweep: final improvement and spread over (fixed
    λ × ``key``), and :func:`corerl_jax.outputs.stats.recommend`'s λ against ``key``."""
    fixed = split(records)[0]
    lams = sorted({float(r["lam"]) for r in fixed})
    values = sorted({float(r[key]) for r in fixed})
    fig = Figure(figsize=(15.0, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    for ax, name, title in ((axes[0], "final_mean", "final improvement (mean)"),
                            (axes[1], "all_episode_std", "std of improvement, all episodes")):
        grid = np.full((len(lams), len(values)), np.nan)
        for r in fixed:
            grid[lams.index(float(r["lam"])), values.index(float(r[key]))] = r[name]
        # The colour scale spans the λ > 0 rows: λ = 0 (learning alone) is often orders of
        # magnitude worse and would paint every other cell one colour. Its cells are
        # clipped to the end of the scale, and their text still gives the true value.
        scale = grid[[i for i, lam in enumerate(lams) if lam > 0]] if len(lams) > 1 else grid
        finite = scale[np.isfinite(scale)]
        lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (None, None)
        image = ax.imshow(grid, aspect="auto", origin="lower", cmap="viridis", vmin=lo,
                          vmax=hi)
        fig.colorbar(image, ax=ax, shrink=0.85,
                     label="colour scale: λ > 0 (λ = 0 clipped)" if len(lams) > 1 else None)
        for (i, j), v in np.ndenumerate(grid):  # dark text on the light end of viridis
            light = np.isfinite(v) and np.clip(image.norm(v), 0, 1) > 0.6
            ax.text(j, i, format_number(v), ha="center", va="center", fontsize=8,
                    color="k" if light else "w")
        ax.set_xticks(range(len(values)), [f"{v:g}" for v in values])
        ax.set_yticks(range(len(lams)), [f"{v:g}" for v in lams])
        ax.set_xlabel(key)
        ax.set_ylabel(r"fixed $\lambda$")
        ax.set_title(title, fontsize=10)
    best = sorted(stats.recommend(records), key=lambda r: r[key])
    axes[2].plot([r[key] for r in best], [r["lam"] for r in best], marker="o")
    axes[2].set_xlabel(key)
    axes[2].set_ylabel(r"recommended $\lambda$")
    axes[2].set_title(r"best $\lambda$ (highest lower 95% bound, final improvement)",
                      fontsize=9)
    axes[2].grid(True, alpha=0.3, linewidth=0.6)
    fig.suptitle(f"the fixed-λ grid against {key}", fontsize=12)
    path = Path(path)
    fig.savefig(path, dpi=DPI)
    return path


def plot_axes_dir(cols: Mapping[str, Sequence], out_dir: str | Path, draw_point) -> list[Path]:
    """Every axis figure, plus the paths ``draw_point(rows, suffix)`` draws per axis point
    (:func:`corerl_jax.outputs.plot.plot_dir` passes its Fig. 3 drawing)."""
    out_dir = Path(out_dir)
    recs = stats.cell_summary(cols)
    keys = axis_columns(cols)
    paths = [plot_axis(cols, key, out_dir / f"axis_{key}.png", recs) for key in keys]
    if len(keys) == 1 and split(recs)[0]:
        paths.append(plot_heatmaps(recs, keys[0], out_dir / f"heatmap_{keys[0]}.png"))
    for suffix, rows in split_by_point(cols):
        paths += draw_point(rows, suffix)
    return paths
