"""The paper's Fig. 3 from a sweep's ``results.csv``: :func:`plot_improvement` (3a, the
improvement over the prior per episode) and :func:`plot_lambda_tradeoff` (3b, performance
and variance against λ).

``python -m corerl_jax.outputs.plot DIR`` redraws a folder's figures from its files. They
are drawn on matplotlib's Agg canvas directly: no pyplot, no display, no global backend.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from corerl_jax.outputs import plot_style
from corerl_jax.outputs.plot_style import (
    _FINAL_FRACTION,
    IMPROVEMENT_PNG,
    LAMBDA_PNG,
    TRADEOFF_PNG,
    _bulk,
    _finite,
    _fmt_num,
    _nanmean_rows,
    _nanstd_rows,
    _save_per_episode_figure,
    _seed_episode_matrix,
    _styles,
    _title,
    _zoom_limits,
    auto_smooth_window,
    moving_average,
    variant_label,
)
from corerl_jax.outputs.results import (
    RESULTS_FILENAME,
    axis_columns,
    columns_as_arrays,
    exclude_diverged,
    final_window,
    format_number,
    read_csv,
    variant_order,
)
from corerl_jax.variants import Variant, fixed_rows, split

__all__ = [
    "auto_smooth_window",
    "main",
    "moving_average",
    "plot_dir",
    "plot_improvement",
    "plot_lambda_tradeoff",
    "variant_label",
]

def plot_improvement(cols: Mapping[str, Sequence], path: str | Path,
                     smooth: int | None = None) -> Path:
    """Fig. 3a: improvement over the prior vs episode, one line per variant; writes and
    returns the PNG ``path``.

    Each seed is smoothed over ``smooth`` episodes (default :func:`auto_smooth_window`);
    the line is the mean over seeds, the band ±1 std. When one variant (typically λ = 0)
    squashes the others (the range > 2.5x theirs, :func:`_zoom_limits`), a right panel
    repeats the means zoomed in without bands, as in the paper.
    """
    c = exclude_diverged(columns_as_arrays(cols))
    if len(c["variant"]) == 0:
        raise ValueError("plot_improvement: no rows to plot")
    order = variant_order(c)
    styles = _styles(order)
    n_episodes = len(np.unique(c["episode"]))
    window = auto_smooth_window(n_episodes) if smooth is None else max(1, int(smooth))

    series = []
    for info in order:
        mask = c["variant"] == info["variant"]
        episodes, m = _seed_episode_matrix(c, mask, "improvement")
        sm = moving_average(m, window)
        mean = _nanmean_rows(sm)
        std = _nanstd_rows(sm) if m.shape[0] > 1 else None
        series.append((info, episodes, mean, std, m.shape[0]))

    curves = {info["variant"]: mean for info, _, mean, _, _ in series}
    zoom = _zoom_limits(curves)
    full_vals = np.concatenate([_finite(mean) for _, _, mean, _, _ in series]
                               + [_finite(mean - std) for _, _, mean, std, _ in series
                                  if std is not None]
                               + [_finite(mean + std) for _, _, mean, std, _ in series
                                  if std is not None] + [np.zeros(1)])
    full_span = float(np.ptp(full_vals)) if full_vals.size else 0.0
    two_panels = zoom is not None and full_span > 2.5 * (zoom[1] - zoom[0])

    fig = Figure(figsize=(12.0, 4.6) if two_panels else (7.6, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2 if two_panels else 1, squeeze=False)[0]
    for k, ax in enumerate(axes):
        banded = k == 0
        for info, episodes, mean, std, _ in series:
            st = styles[info["variant"]]
            ax.plot(episodes, mean, color=st["color"], linestyle=st["linestyle"],
                    linewidth=1.8 if Variant.from_record(info).is_adaptive else 1.5,
                    label=variant_label(info) if k == 0 else None, zorder=3)
            if banded and std is not None:
                ax.fill_between(episodes, mean - std, mean + std, color=st["color"],
                                alpha=0.15, linewidth=0, zorder=2)
        ax.axhline(0.0, color="black", linestyle=(0, (4, 3)), linewidth=1.0,
                   label="prior" if k == 0 else None, zorder=4)
        ax.set_xlabel("episode")
        ax.grid(True, alpha=0.3, linewidth=0.6)
        ax.margins(x=0.01)
    axes[0].set_ylabel("reward improvement over prior")
    if two_panels:
        axes[0].set_title("all variants (±1 std across seeds)", fontsize=10)
        axes[1].set_ylim(*zoom)
        axes[1].set_title("zoomed in (means only)", fontsize=10)
    else:
        n_seeds = max(s[4] for s in series)
        axes[0].set_title("mean ± 1 std across seeds" if n_seeds > 1 else "one seed",
                          fontsize=10)
    return _save_per_episode_figure(fig, c, "improvement over the control prior", window, path)


def _categorical_axis(ax, fixed: Sequence[Mapping[str, Any]]) -> np.ndarray:
    x = np.arange(len(fixed), dtype=float)
    ax.set_xticks(x, [_fmt_num(float(r["lam"])) for r in fixed])
    ax.set_xlim(-0.5, max(len(fixed), 1) - 0.5)
    ax.set_xlabel(r"regularization weight $\lambda$")
    return x


def _perf_limits(fixed: Sequence[Mapping[str, Any]],
                 adaptive: Sequence[Mapping[str, Any]]) -> tuple[float, float] | None:
    """y-limits of the performance panel if a few points (typically λ = 0) would squash
    the others (their extent > 3x that of the bulk, see :func:`_bulk`), else ``None``."""
    rows = [(r, True) for r in fixed] + [(r, False) for r in adaptive]
    means = {i: float(r["final_mean_improvement"]) for i, (r, _) in enumerate(rows)}
    means = {i: m for i, m in means.items() if math.isfinite(m)}
    if len(means) < 3:
        return None

    def extent(keys) -> tuple[float, float]:
        lo = hi = 0.0
        for i in keys:
            r, is_fixed = rows[i]
            e = float(r["final_std_across_seeds"]) if is_fixed else 0.0
            e = e if math.isfinite(e) else 0.0
            lo, hi = min(lo, means[i] - e), max(hi, means[i] + e)
        return lo, hi

    lo, hi = extent(_bulk(means))
    full_lo, full_hi = extent(means)
    span = max(hi - lo, 1e-12)
    if full_hi - full_lo <= 3 * span:
        return None
    # Extra room on a clipped side for the off-scale markers and their labels.
    return (lo - (0.3 if full_lo < lo else 0.08) * span,
            hi + (0.3 if full_hi > hi else 0.08) * span)


def _mark_off_scale(ax, xi: float, value: float, std: float, ylim: tuple[float, float],
                    color: str) -> None:
    lo, hi = ylim
    below = value < lo
    y_edge = lo + 0.035 * (hi - lo) if below else hi - 0.035 * (hi - lo)
    ax.plot([xi], [y_edge], marker="v" if below else "^", color=color, markersize=9,
            linestyle="none", zorder=5)
    text = format_number(value) + (f" ± {format_number(std)}" if math.isfinite(std) else "")
    left_half = xi <= sum(ax.get_xlim()) / 2
    ax.annotate(f"{text}\n(off scale)", (xi, y_edge), xytext=(-5 if left_half else 5,
                                                                 9 if below else -9),
                textcoords="offset points", fontsize=8, color="0.2",
                ha="left" if left_half else "right",
                va="bottom" if below else "top",
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.8},
                zorder=2.5)  # under the error bars (zorder 3)


def plot_lambda_tradeoff(cols: Mapping[str, Sequence], path: str | Path,
                         final_fraction: float = _FINAL_FRACTION) -> Path:
    """Fig. 3b against the fixed λ (categorical positions): the final mean improvement ± std
    across seeds, and the all-episode std (log scale when it spans > 30x), both with their
    95 % bootstrap band; each adaptive variant a dashed horizontal line. Returns ``path``.
    """
    c = exclude_diverged(columns_as_arrays(cols))
    if len(c["variant"]) == 0:
        raise ValueError("plot_lambda_tradeoff: no rows to plot")
    from corerl_jax.outputs import stats

    summary = stats.summarize(c, final_fraction=final_fraction)
    fixed, adaptive = split(summary)
    styles = _styles(summary)

    fig = Figure(figsize=(11.0, 4.2), layout="constrained")
    FigureCanvasAgg(fig)
    ax_perf, ax_var = fig.subplots(1, 2)
    for ax in (ax_perf, ax_var):
        x = _categorical_axis(ax, fixed)
        ax.grid(True, axis="y", alpha=0.3, linewidth=0.6)
    line_color = "#1f77b4"
    ylim = _perf_limits(fixed, adaptive)
    if fixed:
        perf = np.array([r["final_mean_improvement"] for r in fixed], dtype=float)
        err = np.array([r["final_std_across_seeds"] for r in fixed], dtype=float)
        off = np.zeros(len(fixed), dtype=bool)
        if ylim is not None:
            off = (perf < ylim[0]) | (perf > ylim[1])
        ax_perf.errorbar(x, np.where(off, np.nan, perf), yerr=np.where(off, np.nan, err),
                         color=line_color, marker="o", markersize=6, capsize=4,
                         linewidth=1.5, label=r"fixed $\lambda$ (± std across seeds)",
                         zorder=3)
        from corerl_jax.outputs import stats

        ci = {r["variant"]: r for r in stats.cell_summary(c, final_fraction)}
        for ax, name in ((ax_perf, "final_mean"), (ax_var, "all_episode_std")):
            ax.fill_between(x, [ci[r["variant"]][f"{name}_low"] for r in fixed],
                            [ci[r["variant"]][f"{name}_high"] for r in fixed],
                            color=line_color, alpha=0.15, linewidth=0, zorder=1,
                            label="95% bootstrap CI over seeds")
        for i in np.flatnonzero(off):
            _mark_off_scale(ax_perf, x[i], perf[i], err[i], ylim, line_color)
        ax_var.plot(x, [r["all_episode_std"] for r in fixed], color=line_color, marker="s",
                    markersize=6, linewidth=1.5, label=r"fixed $\lambda$", zorder=3)
    else:
        for ax in (ax_perf, ax_var):
            ax.set_xticks([])
            ax.text(0.5, 0.5, r"no fixed-$\lambda$ variants", transform=ax.transAxes,
                    ha="center", va="center", fontsize=10, color="0.5")
    for r in adaptive:
        st = styles[r["variant"]]
        m = float(r["final_mean_improvement"])
        if ylim is not None and not ylim[0] <= m <= ylim[1]:
            # Keep it in the legend, mark its value at the right edge.
            ax_perf.plot([], [], color=st["color"], linestyle="--", label=variant_label(r))
            _mark_off_scale(ax_perf, ax_perf.get_xlim()[1] - 0.25, m, math.nan, ylim,
                            st["color"])
        else:
            ax_perf.axhline(m, color=st["color"], linestyle="--", linewidth=1.6,
                            label=variant_label(r), zorder=2)
        ax_var.axhline(r["all_episode_std"], color=st["color"], linestyle="--",
                       linewidth=1.6, label=variant_label(r), zorder=2)
    ax_perf.axhline(0.0, color="black", linestyle=(0, (4, 3)), linewidth=1.0,
                    label="prior", zorder=1)
    if ylim is None:  # axhline does not pad the view: fit everything drawn, with margins
        vals = [0.0]
        for r in summary:
            m = float(r["final_mean_improvement"])
            e = float(r["final_std_across_seeds"]) if Variant.from_record(r).is_fixed else 0.0
            e = e if math.isfinite(e) else 0.0
            vals += [m - e, m + e]
        vals = _finite(np.array(vals))
        lo, hi = float(vals.min()), float(vals.max())
        pad = 0.08 * (hi - lo) if hi > lo else max(1.0, abs(hi))
        ylim = (lo - pad, hi + pad)
    ax_perf.set_ylim(*ylim)

    stds = _finite(np.array([r["all_episode_std"] for r in summary]))
    if stds.size and stds.min() > 0 and stds.max() / stds.min() > 30:
        ax_var.set_yscale("log")
        ax_var.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax_var.yaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
        ax_var.yaxis.set_minor_formatter(NullFormatter())
    elif stds.size:
        ax_var.set_ylim(0, 1.1 * float(stds.max()) if stds.max() > 0 else 1.0)
    n_final = final_window(max((r["n_episodes"] for r in summary), default=1),
                           final_fraction)
    ax_perf.set_ylabel("final reward improvement over prior")
    ax_perf.set_title(f"performance (mean of the last {n_final} episodes)", fontsize=10)
    ax_var.set_ylabel("std of improvement")
    ax_var.set_title("variance (all episodes, all seeds)", fontsize=10)
    ax_perf.legend(fontsize=9, frameon=False, loc="best")
    ax_var.legend(fontsize=9, frameon=False, loc="best")
    fig.suptitle(_title(c, r"performance–variance trade-off in $\lambda$"), fontsize=12)
    path = Path(path)
    fig.savefig(path, dpi=plot_style.DPI)  # read at call time: a report may set it
    return path


def plot_lambda(cols: Mapping[str, Sequence], path: str | Path,
                smooth: int | None = None) -> Path:
    """The mean λ per episode, one line per variant (±1 std band over seeds), and the
    mean |δ| the adaptive rules saw when ``td_abs_mean`` is recorded. Returns ``path``."""
    c = exclude_diverged(columns_as_arrays(cols))
    if len(c["variant"]) == 0:
        raise ValueError("plot_lambda: no rows to plot")
    order = variant_order(c)
    styles = _styles(order)
    window = (auto_smooth_window(len(np.unique(c["episode"]))) if smooth is None
              else max(1, int(smooth)))
    adaptive = split(order)[1]
    has_td = "td_abs_mean" in c and bool(adaptive)
    fig = Figure(figsize=(12.0, 4.4) if has_td else (7.6, 4.4), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2 if has_td else 1, squeeze=False)[0]
    panels = [(axes[0], order, "lam_mean", "mean λ of the episode")]
    if has_td:
        panels.append((axes[1], adaptive, "td_abs_mean", "mean |TD error| (adaptive)"))
    for ax, infos, col, label in panels:
        for info in infos:
            episodes, m = _seed_episode_matrix(c, c["variant"] == info["variant"], col)
            sm = moving_average(m, window)
            mean = _nanmean_rows(sm)
            st = styles[info["variant"]]
            ax.plot(episodes, mean, color=st["color"], linestyle=st["linestyle"],
                    linewidth=1.6, label=variant_label(info) if ax is axes[0] else None)
            if m.shape[0] > 1:
                std = _nanstd_rows(sm)
                ax.fill_between(episodes, mean - std, mean + std, color=st["color"],
                                alpha=0.15, linewidth=0)
        ax.set_xlabel("episode")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3, linewidth=0.6)
    for info in adaptive:  # the cap the rule saturates at
        if np.isfinite(info.get("lam_max", np.nan)):
            axes[0].axhline(info["lam_max"], color=styles[info["variant"]]["color"],
                            linestyle=":", linewidth=1.0)
    return _save_per_episode_figure(fig, c, "the mixing weight λ per episode", window, path)


def plot_dir(results_dir: str | Path, smooth: int | None = None,
             stability: bool = False) -> list[Path]:
    """Write a sweep folder's figures next to its ``results.csv`` and return their paths:
    ``improvement.png``, ``lambda_tradeoff.png``, ``lambda.png``, ``variance_scaling.png``
    (Theorem 1, with ``probes.npz`` and a λ = 0 variant) and, with ``stability`` on a
    cartpole sweep, ``stability.png`` (Fig. 4: the robust certificate and its adversary).
    Raises ``FileNotFoundError`` without ``results.csv``.
    """
    results_dir = Path(results_dir)
    csv_path = results_dir / RESULTS_FILENAME
    if not csv_path.is_file():
        raise FileNotFoundError(f"no {RESULTS_FILENAME} in {results_dir} (looked for "
                                f"{csv_path}); run the sweep first")
    cols = read_csv(csv_path)
    if axis_columns(cols):  # sweep.axes: the axis figures, and Fig. 3 per axis point
        from corerl_jax.outputs import plot_axes

        def draw(rows, suffix):
            return [plot_improvement(rows, results_dir / f"improvement_{suffix}.png",
                                     smooth=smooth),
                    plot_lambda_tradeoff(rows, results_dir / f"lambda_tradeoff_{suffix}.png")]

        return plot_axes.plot_axes_dir(cols, results_dir, draw)
    paths = [plot_improvement(cols, results_dir / IMPROVEMENT_PNG, smooth=smooth),
             plot_lambda_tradeoff(cols, results_dir / TRADEOFF_PNG),
             plot_lambda(cols, results_dir / LAMBDA_PNG, smooth=smooth)]
    if (results_dir / "probes.npz").is_file():
        from corerl_jax.outputs import variance

        probes = variance.load_probes(results_dir)
        if np.any(probes["lam"] == 0):
            table = variance.scaling_table(probes)
            paths.append(variance.plot_variance_scaling(table,
                                                        results_dir / "variance_scaling.png"))
    if stability and set(cols["env"]) == {"cartpole"} and np.any(fixed_rows(cols)):
        from corerl_jax import stability as stability_lib

        # Fig. 4: the robust certified sets with the late episodes' states (docs/stability.md)
        paths.append(stability_lib.plot_sweep(cols, results_dir))
    return paths


def running_note(results_dir: str | Path) -> str | None:
    """``"sweep running: ..."`` while meta.json is missing (the figures show the episodes
    finished so far, :mod:`corerl_jax.sweep.live`); None when finished."""
    results_dir = Path(results_dir)
    if (results_dir / "meta.json").is_file() or not (results_dir / "progress.json").is_file():
        return None
    try:
        p = json.loads((results_dir / "progress.json").read_text())
        return (f"sweep running: {p['episodes_done']} of {p['episodes']} episodes in"
                f" results.csv; the figures show those")
    except (OSError, ValueError, KeyError):
        return "sweep running: the figures show the episodes in results.csv so far"


def main(argv: Sequence[str] | None = None) -> list[Path]:
    """CLI ``python -m corerl_jax.outputs.plot DIR``: redraw a sweep's figures; returns paths."""
    parser = argparse.ArgumentParser(
        prog="python -m corerl_jax.outputs.plot",
        description="Redraw the CORE-RL Fig. 3 plots from a sweep directory: reads "
                    f"DIR/{RESULTS_FILENAME} and writes DIR/{IMPROVEMENT_PNG} (improvement "
                    f"over the prior per episode) and DIR/{TRADEOFF_PNG} (performance and "
                    "variance against lambda), plus variance_scaling.png (Theorem 1) when "
                    "probes.npz is there and stability.png (Theorem 2, paper Fig. 4) for a "
                    "cartpole sweep.")
    parser.add_argument("results_dir", type=Path, help=f"sweep directory holding "
                        f"{RESULTS_FILENAME}")
    parser.add_argument("--smooth", type=int, default=None, metavar="N",
                        help="moving-average window in episodes (default: "
                             "max(1, n_episodes // 30))")
    parser.add_argument("--no-stability", action="store_true",
                        help="skip stability.png (paper Fig. 4, cartpole only)")
    args = parser.parse_args(argv)
    note = running_note(args.results_dir)
    if note:
        print(note)
    try:
        paths = plot_dir(args.results_dir, smooth=args.smooth, stability=not args.no_stability)
    except (FileNotFoundError, ValueError) as e:
        parser.exit(2, f"error: {e}\n")
    for p in paths:
        print(p)
    return paths


if __name__ == "__main__":
    main()
