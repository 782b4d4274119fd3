"""What every figure of a sweep shares: variant labels and styles, smoothing, the
per-seed episode matrix and its statistics, the zoomed axis limits and saving a figure."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from corerl_jax.outputs.results import final_window
from corerl_jax.variants import Variant

DPI = 100
IMPROVEMENT_PNG = "improvement.png"
TRADEOFF_PNG = "lambda_tradeoff.png"
LAMBDA_PNG = "lambda.png"
# Fixed-λ colours (tab10 without its red, which is kept for the adaptive variant).
_FIXED_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2",
                 "#7f7f7f", "#bcbd22", "#17becf"]
_ADAPTIVE_COLORS = ["#d62728", "#000000", "#b8860b"]
_FINAL_FRACTION = 0.1


def _fmt_num(x: float) -> str:
    return f"{x:g}"


def variant_label(info: Mapping[str, Any]) -> str:
    """``λ = 4`` for a fixed variant; name and cap for an adaptive one (``adaptive (λ_max =
    15)``), so that two adaptive variants stay apart."""
    v = Variant.from_record(info)
    if v.is_fixed:
        return rf"$\lambda = {_fmt_num(v.lam)}$"
    if math.isnan(v.lam_max):
        return v.name
    return rf"{v.name} ($\lambda_{{\max}} = {_fmt_num(v.lam_max)}$)"


def _styles(order: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, Any]]:
    styles: dict[str, dict[str, Any]] = {}
    n_fixed = n_adaptive = 0
    for info in order:
        if Variant.from_record(info).is_fixed:
            color = _FIXED_COLORS[n_fixed % len(_FIXED_COLORS)]
            n_fixed += 1
            styles[info["variant"]] = {"color": color, "linestyle": "-"}
        else:
            color = _ADAPTIVE_COLORS[n_adaptive % len(_ADAPTIVE_COLORS)]
            n_adaptive += 1
            styles[info["variant"]] = {"color": color, "linestyle": "--"}
    return styles


def auto_smooth_window(n_episodes: int) -> int:
    """Default moving-average window: ``max(1, n_episodes // 30)``."""
    return max(1, int(n_episodes) // 30)


def moving_average(x: np.ndarray, window: int) -> np.ndarray:
    """Centred moving average along the last axis, same length as ``x``: the window shrinks
    at the ends (no padding bias), NaN entries are ignored (an all-NaN window stays NaN)."""
    x = np.asarray(x, dtype=np.float64)
    window = int(window)
    if window <= 1 or x.shape[-1] == 0:
        return x.copy()
    ok = ~np.isnan(x)
    pad = [(0, 0)] * (x.ndim - 1) + [(1, 0)]
    csum = np.pad(np.cumsum(np.where(ok, x, 0.0), axis=-1), pad)
    ccnt = np.pad(np.cumsum(ok, axis=-1), pad)
    n = x.shape[-1]
    i = np.arange(n)
    lo = np.clip(i - window // 2, 0, n)
    hi = np.clip(i + (window - 1) // 2 + 1, 0, n)
    total = csum[..., hi] - csum[..., lo]
    count = ccnt[..., hi] - ccnt[..., lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _seed_episode_matrix(c: Mapping[str, np.ndarray], mask: np.ndarray,
                         col: str) -> tuple[np.ndarray, np.ndarray]:
    """``(episodes, M)`` with ``M[seed_index, episode_index]`` (NaN where missing)."""
    seeds = np.unique(c["seed"][mask])
    episodes = np.unique(c["episode"][mask])
    m = np.full((len(seeds), len(episodes)), np.nan)
    m[np.searchsorted(seeds, c["seed"][mask]),
      np.searchsorted(episodes, c["episode"][mask])] = c[col][mask]
    return episodes, m


def _nanmean_rows(m: np.ndarray) -> np.ndarray:
    ok = ~np.isnan(m)
    cnt = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(cnt > 0, np.where(ok, m, 0.0).sum(axis=0) / np.maximum(cnt, 1),
                        np.nan)


def _nanstd_rows(m: np.ndarray) -> np.ndarray:
    mean = _nanmean_rows(m)
    return np.sqrt(_nanmean_rows((m - mean) ** 2))


def _title(c: Mapping[str, np.ndarray], what: str) -> str:
    algos = "/".join(dict.fromkeys(str(a).upper() for a in c["algo"])) or "?"
    envs = "/".join(dict.fromkeys(str(e) for e in c["env"])) or "?"
    return f"{algos} on {envs}: {what}"


def _finite(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64).ravel()
    return x[np.isfinite(x)]


def _bulk(values: Mapping[str, float]) -> list[str]:
    """Keys whose value lies within 4 robust scales of the median value (the scale is the
    inner IQR of the values, at least a quarter of the median's magnitude); all keys if
    that leaves none."""
    f = np.array(list(values.values()), dtype=np.float64)
    med = float(np.median(f))
    # inner quartiles (no interpolation towards an outlier): with 4 variants, one far
    # outlier would otherwise inflate the interpolated IQR and keep itself in the bulk
    q25 = np.percentile(f, 25, method="higher")
    q75 = np.percentile(f, 75, method="lower")
    scale = max(float(q75 - q25), 0.25 * abs(med))
    keep = [k for k, x in values.items() if abs(x - med) <= 4 * scale] if scale > 0 else []
    return keep or list(values)


def _zoom_limits(curves: dict[str, np.ndarray]) -> tuple[float, float] | None:
    """y-limits that show 0 and the variants whose final mean (last 10 % of the curve) is
    in the :func:`_bulk`: the 5th..100th percentile of the kept curves' second half (a slow
    learner's early transient would set the scale), padded by 8 %; ``None`` if none is
    finite.
    """
    finals = {}
    for v, y in curves.items():
        y = np.asarray(y)
        tail = _finite(y[len(y) - final_window(len(y), _FINAL_FRACTION):]) if len(y) else y
        if tail.size:
            finals[v] = float(np.mean(tail))
    if not finals:
        return None
    keep = _bulk(finals)
    lo_vals, hi_vals = [], []
    for v in keep:
        y = np.asarray(curves[v])
        y = _finite(y[len(y) // 2:]) if len(y) > 1 else _finite(y)
        if not y.size:
            continue
        lo_vals.append(np.percentile(y, 5))
        hi_vals.append(np.max(y))
    if not lo_vals:
        return None
    lo, hi = min(min(lo_vals), 0.0), max(max(hi_vals), 0.0)
    span = hi - lo
    if span <= 0:
        span = max(abs(hi), 1.0)
    return lo - 0.08 * span, hi + 0.08 * span


def _save_per_episode_figure(fig, c, what: str, window: int, path) -> Path:
    """Title (with the smoothing note), legend on the right, PNG at ``path``."""
    # on its own line: one-panel figures are too narrow for title and note together
    smooth_note = f"\n(moving average over {window} episodes)" if window > 1 else ""
    fig.suptitle(_title(c, what) + smooth_note, fontsize=12)
    fig.legend(loc="outside right center", frameon=False, fontsize=10)
    path = Path(path)
    fig.savefig(path, dpi=DPI)
    return path
