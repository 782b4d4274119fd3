"""Statistics a reviewer accepts: bootstrap confidence intervals over seeds, per grid cell.

With few seeds a mean ± std says little. Per cell (axis values × variant)
:func:`cell_summary` gives 95 % percentile-bootstrap intervals (Agarwal et al., NeurIPS
2021, the estimators of ``rliable``) of: the final improvement (each seed's mean over its
final window) as a mean and an interquartile mean (robust to one odd seed); the std of the
improvement over all episodes of all seeds (the paper's variance measure); and the
probability of improvement ``P(X > Y)`` (ties ½) of the final return over the same point's
λ = 0 variant and over the prior. The bootstrap is stratified (each stratum resampled
within itself); runs of one seed index share random keys across cells, so a comparison
resamples seed indices jointly. A fixed generator seed makes the intervals deterministic.
``rliable`` itself is not used: it pulls in nine packages for about 60 lines of estimators
(checked against SciPy and exact enumeration in tests/test_stats.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from corerl_jax.outputs.results import (
    axis_columns,
    columns_as_arrays,
    exclude_diverged,
    final_window,
    format_number,
    variant_order,
)
from corerl_jax.variants import Variant

N_BOOT = 2000  # bootstrap resamples: the interval's Monte Carlo error is ~1 % of its width
CONFIDENCE = 0.95
SEED = 0  # generator seed of every bootstrap: deterministic intervals
SUMMARY_FILENAME = "summary.csv"


# --------------------------------------------------------------------------- estimators


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean along ``axis`` (``scipy.stats.trim_mean(x, 0.25)``), vectorized
    so that it runs on all bootstrap resamples at once."""
    x = np.sort(np.moveaxis(np.asarray(x, np.float64), axis, -1), axis=-1)
    n = x.shape[-1]
    cut = int(0.25 * n)
    return np.mean(x[..., cut:n - cut], axis=-1)


def mean(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """Plain mean along ``axis`` (named so that it sits beside :func:`iqm`)."""
    return np.mean(np.asarray(x, np.float64), axis=axis)


def pooled_std(moments: np.ndarray, axis: int = -2) -> np.ndarray:
    """Std (ddof=0) over all episodes of the runs ``moments[..., i, :] = [count, mean,
    mean²]``: exactly ``np.std`` of the concatenated episodes, at no cost per episode."""
    m = np.moveaxis(np.asarray(moments, np.float64), axis, -2)
    n, mu, sq = m[..., 0], m[..., 1], m[..., 2]
    total = np.sum(n, axis=-1)
    mu_all = np.sum(n * mu, axis=-1) / total
    var = np.sum(n * sq, axis=-1) / total - mu_all**2
    return np.sqrt(np.maximum(var, 0.0))


def run_moments(x: np.ndarray) -> np.ndarray:
    """``[count, mean, mean of squares]`` of one run's episodes (input of :func:`pooled_std`)."""
    x = np.asarray(x, np.float64)
    return np.array([x.size, np.mean(x), np.mean(x * x)])


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """``P(X > Y) + ½ P(X = Y)`` over all pairs of ``x[..., i]``, ``y[..., j]`` (Mann–Whitney
    U over ``n·m``), vectorized over leading (resample) axes."""
    x = np.asarray(x, np.float64)[..., :, None]
    y = np.asarray(y, np.float64)[..., None, :]
    return np.mean((x > y) + 0.5 * (x == y), axis=(-2, -1))


def paired_poi(pairs: np.ndarray) -> np.ndarray:
    """:func:`probability_of_improvement` of ``pairs[..., :, 0]`` over ``pairs[..., :, 1]``."""
    pairs = np.asarray(pairs, np.float64)
    return probability_of_improvement(pairs[..., 0], pairs[..., 1])


# --------------------------------------------------------------------------- bootstrap


def stratified_bootstrap(strata: Sequence[np.ndarray], statistic: Callable,
                         n_boot: int = N_BOOT, seed: int = SEED) -> np.ndarray:
    """``statistic`` on ``n_boot`` resamples, each stratum ``[n_k, ...]`` (one row per run)
    resampled with replacement within itself; ``statistic`` maps the list of resampled
    strata ``[n_boot, n_k, ...]`` to ``[n_boot]``."""
    rng = np.random.default_rng(seed)
    resampled = []
    for s in strata:
        s = np.asarray(s, np.float64)
        idx = rng.integers(0, s.shape[0], size=(n_boot, s.shape[0]))
        resampled.append(s[idx])
    return np.asarray(statistic(resampled), np.float64)


def interval(strata: Sequence[np.ndarray], statistic: Callable, *, n_boot: int = N_BOOT,
             confidence: float = CONFIDENCE, seed: int = SEED) -> tuple[float, float, float]:
    """``(point, low, high)``: ``statistic`` (as in :func:`stratified_bootstrap`) on the data
    and its percentile bootstrap interval; NaN throughout when a stratum is empty."""
    strata = [np.asarray(s, np.float64) for s in strata]
    if not strata or any(s.shape[0] == 0 for s in strata):
        return math.nan, math.nan, math.nan
    point = float(np.asarray(statistic([s[None] for s in strata]))[0])
    boots = stratified_bootstrap(strata, statistic, n_boot, seed)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(boots, [tail, 100 - tail])
    return point, float(low), float(high)


# --------------------------------------------------------------------------- per seed


def _runs(c: Mapping[str, np.ndarray], mask: np.ndarray, final_fraction: float,
          where: str = "") -> dict:
    """Per seed index in ``mask``: final-window means (episodes in order) and all-episode
    moments. A repeated episode is a ``ValueError`` (``where`` starts its message)."""
    out: dict[str, dict[int, Any]] = {"final_imp": {}, "final_ret": {}, "final_prior": {},
                                      "final_eval": {}, "moments": {}}
    for seed in np.unique(c["seed"][mask]):
        idx = np.flatnonzero(mask & (c["seed"] == seed))
        idx = idx[np.argsort(c["episode"][idx], kind="stable")]
        eps = c["episode"][idx]
        if np.any(eps[1:] == eps[:-1]):
            dup = int(eps[1:][eps[1:] == eps[:-1]][0])
            raise ValueError(f"{where}seed {int(seed)}: episode {dup} appears more than once")
        last = idx[len(idx) - final_window(len(idx), final_fraction):]
        s = int(seed)
        out["final_imp"][s] = float(np.mean(c["improvement"][last]))
        out["final_ret"][s] = float(np.mean(c["episode_return"][last]))
        out["final_prior"][s] = float(np.mean(c["prior_return"][last]))
        out["final_eval"][s] = c["eval_return"][last]
        out["moments"][s] = run_moments(c["improvement"][idx])
    return out


def _paired(a: dict[int, float], b: dict[int, float]) -> np.ndarray:
    """``[n, 2]`` rows ``(a[s], b[s])`` for the seed indices both have (sorted)."""
    common = sorted(set(a) & set(b))
    return np.array([[a[s], b[s]] for s in common], np.float64).reshape(-1, 2)


# --------------------------------------------------------------------------- per variant


def _nan_stat(fn, x: np.ndarray) -> float:
    x = x[~np.isnan(x)]
    return float(fn(x)) if x.size else math.nan


def summarize(cols: Mapping[str, Sequence], final_fraction: float = 0.1) -> list[dict]:
    """One record per variant (fixed by λ, then adaptive), a seed's final window its last
    :func:`final_window` episodes: ``variant, lam_mode, lam, lam_max``, ``n_seeds``,
    ``n_episodes``, ``n_rows``; mean and std (ddof=0) over seeds of the final-window mean
    improvement (``final_mean_improvement``, ``final_std_across_seeds``), return and prior
    return; ``all_episode_std`` and ``mean_improvement_all`` over all episodes and seeds
    (the paper's variance); ``lam_mean``; ``mean_max_*``, ``max_max_*`` per ``max_*``
    column; ``final_mean_eval_return``. ``ValueError`` on missing columns, a duplicated
    ``(variant, seed, episode)`` or a bad ``final_fraction``.
    """
    c = exclude_diverged(columns_as_arrays(cols))
    final_window(1, final_fraction)  # validates the fraction
    max_cols = [name for name in c if name.startswith("max_")]
    summary: list[dict] = []
    for info in variant_order(c):
        in_variant = c["variant"] == info["variant"]
        runs = _runs(c, in_variant, final_fraction, where=f"variant {info['variant']!r}, ")
        imp = c["improvement"][in_variant]
        rec: dict[str, Any] = dict(info)
        rec.update(
            n_seeds=len(runs["final_imp"]),
            n_episodes=len(np.unique(c["episode"][in_variant])),
            n_rows=int(np.count_nonzero(in_variant)),
            final_mean_improvement=float(np.mean(list(runs["final_imp"].values()))),
            final_std_across_seeds=float(np.std(list(runs["final_imp"].values()))),
            all_episode_std=float(np.std(imp)),
            mean_improvement_all=float(np.mean(imp)),
            final_mean_return=float(np.mean(list(runs["final_ret"].values()))),
            final_mean_prior_return=float(np.mean(list(runs["final_prior"].values()))),
            lam_mean=float(np.mean(c["lam_mean"][in_variant])),
        )
        for name in max_cols:
            rec[f"mean_{name}"] = _nan_stat(np.mean, c[name][in_variant])
            rec[f"max_{name}"] = _nan_stat(np.max, c[name][in_variant])
        rec["final_mean_eval_return"] = _nan_stat(
            np.mean, np.concatenate(list(runs["final_eval"].values())))
        summary.append(rec)
    return summary


# --------------------------------------------------------------------------- per cell


def cells(c: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    """One dict per (axis values, variant): points in order of first appearance (grid
    order), variants as :func:`corerl_jax.outputs.results.variant_order` sorts them. Keys:
    every axis column, ``variant``, ``lam_mode``, ``lam``, ``lam_max``."""
    axes = axis_columns(c)
    n = len(c["variant"])
    points: list[tuple] = []
    for i in range(n):
        p = tuple(float(c[a][i]) for a in axes)
        if p not in points:
            points.append(p)
    out = []
    for p in points:
        mask = _point_mask(c, axes, p)
        for info in variant_order({k: v[mask] for k, v in c.items()}):
            out.append({**dict(zip(axes, p, strict=True)), **info})
    return out


def _point_mask(c: Mapping[str, np.ndarray], axes: Sequence[str], point: Sequence[float]):
    mask = np.ones(len(c["variant"]), bool)
    for a, v in zip(axes, point, strict=True):
        mask &= c[a] == v
    return mask


def cell_summary(cols: Mapping[str, Sequence], final_fraction: float = 0.1, *,
                 n_boot: int = N_BOOT, seed: int = SEED) -> list[dict[str, Any]]:
    """One record per grid cell: :func:`cells`' keys, ``n_seeds``, and each of
    :data:`STAT_NAMES` with ``_low`` and ``_high`` (the 95 % interval); ``poi_vs_lam0`` is
    NaN without a λ = 0 variant at the point. Diverged runs are left out; a cell with none
    left keeps its row (``n_seeds`` 0, NaN statistics).
    """
    every = columns_as_arrays(cols)
    c = exclude_diverged(every)
    final_window(1, final_fraction)  # validates the fraction
    axes = axis_columns(c)
    out = []
    runs_at: dict[tuple, dict] = {}
    for cell in cells(c):
        point = tuple(cell[a] for a in axes)
        mask = _point_mask(c, axes, point) & (c["variant"] == cell["variant"])
        runs = _runs(c, mask, final_fraction)
        runs_at[(*point, cell["variant"])] = runs
        out.append((cell, point, runs))
    records = []
    for cell, point, runs in out:
        lam0 = next((runs_at[(*point, o["variant"])] for o, p, _ in out
                     if p == point and _is_lam0(o)), None)
        imp = np.array(list(runs["final_imp"].values()))
        moments = np.array(list(runs["moments"].values())).reshape(-1, 3)
        rec = dict(cell, n_seeds=len(imp))
        kw = {"n_boot": n_boot, "seed": seed}
        estimates = {
            "final_mean": interval([imp], lambda s: mean(s[0]), **kw),
            "final_iqm": interval([imp], lambda s: iqm(s[0]), **kw),
            "all_episode_std": interval([moments], lambda s: pooled_std(s[0]), **kw),
            "poi_vs_lam0": (interval([_paired(runs["final_ret"], lam0["final_ret"])],
                                     lambda s: paired_poi(s[0]), **kw)
                            if lam0 is not None else (math.nan,) * 3),
            "poi_vs_prior": interval([_paired(runs["final_ret"], runs["final_prior"])],
                                     lambda s: paired_poi(s[0]), **kw),
        }
        for name, (point_est, low, high) in estimates.items():
            rec[name], rec[f"{name}_low"], rec[f"{name}_high"] = point_est, low, high
        records.append(rec)
    # every cell, diverged runs included (cells() itself leaves them out)
    flags = {"diverged": np.zeros(len(every["variant"]))} if "diverged" in every else {}
    return _with_diverged_cells(records, cells({**every, **flags}))


def _is_lam0(record: Mapping[str, Any]) -> bool:
    v = Variant.from_record(record)
    return v.is_fixed and v.lam == 0


def _with_diverged_cells(records: list[dict], all_cells: list[dict]) -> list[dict]:
    """``records`` plus a NaN row for every cell of ``all_cells`` without one, in order."""
    if len(records) == len(all_cells):
        return records
    keys = [*(k for k in all_cells[0] if "." in k), "variant"]  # axis values, variant
    have = {tuple(r[k] for k in keys): r for r in records}
    empty = {f"{s}{t}": math.nan for s in STAT_NAMES for t in ("", "_low", "_high")}
    return [have.get(tuple(cell[k] for k in keys), {**cell, "n_seeds": 0, **empty})
            for cell in all_cells]


STAT_NAMES = ("final_mean", "final_iqm", "all_episode_std", "poi_vs_lam0", "poi_vs_prior")


def summary_columns(records: Sequence[Mapping[str, Any]]) -> list[str]:
    """Column order of ``summary.csv``: cell keys, ``n_seeds``, then each statistic's triple."""
    if not records:
        return []
    head = [k for k in records[0] if k not in ("n_seeds",) and not k.startswith(STAT_NAMES)]
    return head + ["n_seeds"] + [f"{s}{t}" for s in STAT_NAMES for t in ("", "_low", "_high")]


def recommend(records: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per axis point, the fixed λ with the best lower 95 % bound of the final improvement:
    its axis values, ``variant``, ``lam``, ``final_mean_low`` and ``adaptive`` (``{name:
    bound}`` of the point's adaptive variants, to compare). NaN bounds are skipped."""
    best: dict[tuple, Mapping[str, Any]] = {}
    adaptive: dict[tuple, dict[str, float]] = {}
    for r in records:
        point = tuple((k, r[k]) for k in r if "." in k)
        if Variant.from_record(r).is_adaptive:
            adaptive.setdefault(point, {})[str(r["variant"])] = r["final_mean_low"]
        elif np.isfinite(r["final_mean_low"]) and (
                point not in best or r["final_mean_low"] > best[point]["final_mean_low"]):
            best[point] = r
    return [{**dict(p), "variant": r["variant"], "lam": r["lam"],
             "final_mean_low": r["final_mean_low"], "adaptive": adaptive.get(p, {})}
            for p, r in best.items()]


def _ci(r: Mapping[str, Any], name: str) -> str:
    f = format_number
    return f"{f(r[name])} [{f(r[name + '_low'])}, {f(r[name + '_high'])}]"


def format_table(records: Sequence[Mapping[str, Any]]) -> str:
    """A compact plain-text table of :func:`cell_summary`, then the λ recommendation(s)."""
    if not records:
        return "no runs to summarize (every run diverged?)\n"
    axes = [k for k in records[0] if "." in k]
    head = [*axes, "variant", "seeds", "final mean [95% CI]", "final IQM [95% CI]",
            "all-episode std [95% CI]", "P(>λ=0)", "P(>prior)"]
    rows = []
    for r in records:
        rows.append([*(format_number(r[a]) for a in axes), str(r["variant"]), str(r["n_seeds"]),
                     _ci(r, "final_mean"), _ci(r, "final_iqm"), _ci(r, "all_episode_std"),
                     format_number(r["poi_vs_lam0"]), format_number(r["poi_vs_prior"])])
    widths = [max(len(h), *(len(row[j]) for row in rows)) for j, h in enumerate(head)]
    line = lambda cells_: "  ".join(x.ljust(w) for x, w in zip(cells_, widths, strict=True))  # noqa: E731
    lines = [line(head), *(line(row) for row in rows)]
    for rec in recommend(records):
        where = ", ".join(f"{a}={format_number(rec[a])}" for a in axes)
        lines.append(f"recommended λ{' at ' + where if where else ''}: {format_number(rec['lam'])}"
                     f" (best lower 95% bound of the final improvement,"
                     f" {format_number(rec['final_mean_low'])}"
                     + "".join(f"; {name}: {format_number(low)}"
                               for name, low in rec["adaptive"].items() if np.isfinite(low))
                     + ")")
    return "\n".join(lines) + "\n"


def markdown_table(records: Sequence[Mapping[str, Any]]) -> str:
    """:func:`format_table`'s numbers as a markdown table, for the reproduction reports."""
    axes = [k for k in records[0] if "." in k] if records else []
    head = [*axes, "variant", "seeds", "final improvement, mean [95% CI]", "IQM [95% CI]",
            "all-episode std [95% CI]", "P(> λ=0)", "P(> prior)"]
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join([":---"] * (len(axes) + 1) + ["---:"] * (len(head) - len(axes) - 1))
             + "|"]
    for r in records:
        row = [*(format_number(r[a]) for a in axes), str(r["variant"]), str(r["n_seeds"]),
               _ci(r, "final_mean"), _ci(r, "final_iqm"), _ci(r, "all_episode_std"),
               _ci(r, "poi_vs_lam0"), _ci(r, "poi_vs_prior")]
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def write_summary(path, records: Sequence[Mapping[str, Any]]):
    """Write ``summary.csv`` atomically, floats and NaN spelled as in results.csv."""
    import csv

    from corerl_jax.runtime import atomic

    names = summary_columns(records)

    def cell(value: Any) -> str:
        if isinstance(value, str):
            return value
        x = float(value)
        return "" if math.isnan(x) else repr(int(x) if isinstance(value, int) else x)

    def write(f) -> None:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(names)
        for r in records:
            w.writerow([cell(r[n]) for n in names])

    return atomic.atomic_write(path, write)


def summary_markdown(summary: Sequence[Mapping[str, Any]]) -> str:
    """A markdown table of :func:`summarize`'s main numbers, one row per variant."""
    has_theta = any("mean_max_abs_theta" in r for r in summary)
    has_eval = any(not math.isnan(float(r.get("final_mean_eval_return", math.nan)))
                   for r in summary)
    head = ["variant", "seeds", "episodes", "final improvement (mean ± std over seeds)",
            "all-episode std", "mean improvement (all)"]
    if has_eval:
        head.append("final eval return")
    if has_theta:
        head.append(r"mean max \|θ\|")  # pipes escaped inside a table cell
    head.append("mean λ")
    lines = ["| " + " | ".join(head) + " |",
             "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|"]
    fmt = format_number
    for r in summary:
        row = [str(r["variant"]).replace("|", r"\|"), str(r["n_seeds"]), str(r["n_episodes"]),
               f"{fmt(r['final_mean_improvement'])} ± {fmt(r['final_std_across_seeds'])}",
               fmt(r["all_episode_std"]), fmt(r["mean_improvement_all"])]
        if has_eval:
            row.append(format_number(r.get("final_mean_eval_return", math.nan)))
        if has_theta:
            row.append(format_number(r.get("mean_max_abs_theta", math.nan)))
        row.append(format_number(r["lam_mean"]))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"
