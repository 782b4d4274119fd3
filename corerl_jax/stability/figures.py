"""Figures and sweep summaries of the stability analyses (paper Fig. 4)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from corerl_jax.stability.common import DPI, THETA_INDEX, X_INDEX
from corerl_jax.stability.paper import StabilityConstants, StabilityResult, stability_region
from corerl_jax.variants import fixed_rows


# =====================================================================================
# Comparison with a sweep (paper Fig. 4)
# =====================================================================================
def _as_result(constants_or_result, lams) -> StabilityResult:
    if isinstance(constants_or_result, StabilityResult):
        r = constants_or_result
        return stability_region(r.constants, lams, model_error=r.model_error, box=r.box,
                                trajectory_d=r.trajectory_d)
    if isinstance(constants_or_result, StabilityConstants):
        return stability_region(constants_or_result, lams)
    raise TypeError("expected a StabilityResult or StabilityConstants, got "
                    f"{type(constants_or_result).__name__}")


def _run_maxima(cols: Mapping[str, Any]) -> list[dict[str, Any]]:
    """Per fixed lam: per-run (seed) maxima over all episodes of max_abs_theta/max_abs_x."""
    for k in ("variant", "lam_mode", "lam", "seed", "max_abs_theta", "max_abs_x"):
        if k not in cols:
            raise ValueError(f"results: missing column {k!r}")
    variant = np.asarray(cols["variant"]).astype(str)
    lam = np.asarray(cols["lam"], np.float64)
    seed = np.asarray(cols["seed"]).astype(np.int64)
    th = np.asarray(cols["max_abs_theta"], np.float64)
    xx = np.asarray(cols["max_abs_x"], np.float64)
    n = len(variant)
    div = np.asarray(cols["diverged"], np.float64) if "diverged" in cols else np.zeros(n)
    fixed = fixed_rows(cols)
    out = []
    for lv in np.unique(lam[fixed & np.isfinite(lam)]):
        m = fixed & (lam == lv)
        runs = []
        for v, s in sorted({(str(a), int(b)) for a, b in zip(variant[m], seed[m], strict=True)}):
            r = m & (variant == v) & (seed == s)
            diverged = bool(np.any(div[r] > 0) or np.any(~np.isfinite(th[r]))
                            or np.any(~np.isfinite(xx[r])))
            runs.append({"variant": v, "seed": s, "diverged": diverged,
                         "max_abs_theta": math.inf if diverged else float(np.max(th[r])),
                         "max_abs_x": math.inf if diverged else float(np.max(xx[r]))})
        out.append({"lam": float(lv), "runs": runs})
    return out


def stability_summary(cols: Mapping[str, Any], result) -> list[dict[str, Any]]:
    """Per fixed lam, the measured maxima over all runs (``inf`` if one diverged) against
    ``result``'s bounds (:class:`StabilityResult` or :class:`StabilityConstants`): ``lam,
    max_abs_theta, max_abs_x, theta_bound, x_bound, inside``, the continuous bounds,
    ``n_runs, n_diverged`` and ``inside_box`` (within C's box, ``None`` if unknown)."""
    groups = _run_maxima(cols)
    if not groups:
        return []
    res = _as_result(result, [g["lam"] for g in groups])
    out = []
    for i, g in enumerate(groups):
        th = max(r["max_abs_theta"] for r in g["runs"])
        xx = max(r["max_abs_x"] for r in g["runs"])
        tb, xb = float(res.theta_bound[i]), float(res.x_bound[i])
        inside_box = None
        if res.box is not None:
            inside_box = bool(th <= res.box[THETA_INDEX] and xx <= res.box[X_INDEX])
        out.append({"lam": g["lam"], "max_abs_theta": th, "max_abs_x": xx, "theta_bound": tb,
                    "x_bound": xb, "inside": bool(th <= tb and xx <= xb),
                    "theta_bound_continuous": float(res.theta_bound_continuous[i]),
                    "x_bound_continuous": float(res.x_bound_continuous[i]),
                    "n_runs": len(g["runs"]),
                    "n_diverged": sum(r["diverged"] for r in g["runs"]),
                    "inside_box": inside_box})
    return out


_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
           "#bcbd22", "#17becf"]


def _quarter_ellipse(c: StabilityConstants, level: float, n: int = 400) -> np.ndarray:
    """Boundary points with theta, x > 0 of the projection of ``{s'Ps <= level}`` on
    (theta, x): ``{y : y' S^{-1} y <= level}``, ``S = (P^{-1})`` restricted to (theta, x)."""
    idx = [THETA_INDEX, X_INDEX]
    S = np.linalg.inv(c.P)[np.ix_(idx, idx)]
    L = np.linalg.cholesky(S)
    t = np.linspace(0.0, 2 * np.pi, 4 * n)
    y = math.sqrt(level) * (L @ np.stack([np.cos(t), np.sin(t)]))
    keep = (y[0] > 0) & (y[1] > 0)
    y = y[:, keep]
    return y[:, np.argsort(y[0])]


def plot_stability(cols: Mapping[str, Any], constants_or_result, path) -> Path:
    """The paper's Fig. 4 for a sweep as a PNG at ``path`` (returned): per fixed lam the set
    ``{s'Ps <= c(lam)}`` projected on (theta, x) with each run's largest excursion, and
    those against lam with the discrete (solid) and continuous-formula (dotted) bounds and
    C's box (grey)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    groups = _run_maxima(cols)
    if not groups:
        raise ValueError("plot_stability: no fixed-lambda variant in the results")
    res = _as_result(constants_or_result, [g["lam"] for g in groups])
    c = res.constants
    fig = Figure(figsize=(12.5, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax_set, ax_lam = fig.subplots(1, 2)
    finite_vals = [v for g in groups for r in g["runs"]
                   for v in (r["max_abs_theta"], r["max_abs_x"]) if math.isfinite(v) and v > 0]
    if res.box is not None:
        finite_vals += [res.box[THETA_INDEX], res.box[X_INDEX]]
    floor = min([*finite_vals, float(np.min(res.theta_bound)), float(np.min(res.x_bound))]) / 4
    for i, g in enumerate(groups):
        color = _COLORS[i % len(_COLORS)]
        y = _quarter_ellipse(c, float(res.level[i]))
        keep = (y[0] > floor) & (y[1] > floor)
        ax_set.plot(y[0, keep], y[1, keep], color=color, lw=1.5,
                    label=rf"$\lambda = {g['lam']:g}$")
        ax_set.plot([res.theta_bound[i]] * 2, [floor, res.x_bound[i]], color=color, lw=0.7,
                    ls=":")
        ax_set.plot([floor, res.theta_bound[i]], [res.x_bound[i]] * 2, color=color, lw=0.7,
                    ls=":")
        ok = [r for r in g["runs"] if not r["diverged"]]
        ax_set.plot([r["max_abs_theta"] for r in ok], [r["max_abs_x"] for r in ok], "o",
                    color=color, ms=5, mec="k", mew=0.5)
    ax_set.plot([], [], "o", color="0.7", mec="k", mew=0.5,
                label=r"a run's max $(|\theta|, |x|)$")
    if res.box is not None:
        bt, bx = res.box[THETA_INDEX], res.box[X_INDEX]
        ax_set.plot([bt, bt, floor], [floor, bx, bx], color="0.4", lw=1.0, ls="--",
                    label="state box of C")
    top = [v for g in groups for r in g["runs"] if not r["diverged"]
           for v in (r["max_abs_theta"], r["max_abs_x"])]
    ax_set.set_xlim(floor, 2.0 * max([float(np.max(res.theta_bound)), *top]))
    ax_set.set_ylim(floor, 2.0 * max([float(np.max(res.x_bound)), *top]))
    ax_set.set_xscale("log")
    ax_set.set_yscale("log")
    ax_set.set_xlabel(r"$\max |\theta|$ (rad)")
    ax_set.set_ylabel(r"$\max |x|$ (m)")
    ax_set.set_title(r"$S_{st}$: $\{s^\top P s \leq c(\lambda)\}$ on $(\theta, x)$ "
                     "(dotted: its bounding box)", fontsize=10)
    ax_set.legend(fontsize=7, loc="lower right")

    xi = np.arange(len(groups), dtype=float)
    for k, (key, bound, bound_c, marker, color, name) in enumerate((
            ("max_abs_theta", res.theta_bound, res.theta_bound_continuous, "o", "#1f77b4",
             r"$|\theta|$"),
            ("max_abs_x", res.x_bound, res.x_bound_continuous, "s", "#ff7f0e", r"$|x|$"))):
        off = -0.08 if k == 0 else 0.08
        for i, g in enumerate(groups):
            vals = [r[key] for r in g["runs"] if not r["diverged"]]
            ax_lam.plot([xi[i] + off] * len(vals), vals, marker, color=color, ms=4, alpha=0.5,
                        mec="none")
        best = [max([r[key] for r in g["runs"] if not r["diverged"]] or [math.nan])
                for g in groups]
        ax_lam.plot(xi + off, best, marker + "-", color=color, ms=6, label=f"measured max {name}")
        ax_lam.plot(xi, bound, "-", color=color, lw=2, alpha=0.8,
                    label=f"bound on {name} (discrete)")
        ax_lam.plot(xi, bound_c, ":", color=color, lw=1.5, label=f"bound on {name} (paper formula)")
        if res.box is not None:
            ax_lam.axhline(res.box[THETA_INDEX if k == 0 else X_INDEX], color=color, lw=0.8,
                           ls="--", alpha=0.6, label=f"box of C, {name}")
    for i, g in enumerate(groups):
        nd = sum(r["diverged"] for r in g["runs"])
        if nd:
            ax_lam.annotate(f"{nd} diverged", (xi[i], 1.0), xycoords=("data", "axes fraction"),
                            xytext=(0, -12), textcoords="offset points", ha="center",
                            fontsize=8, color="red")
    ax_lam.set_yscale("log")
    ax_lam.set_xticks(xi, [f"{g['lam']:g}" for g in groups])
    ax_lam.set_xlim(-0.5, len(groups) - 0.5)
    ax_lam.set_xlabel(r"regularization weight $\lambda$")
    ax_lam.set_ylabel("max over all training episodes")
    ax_lam.set_title(r"maximum deviation vs. the stability region", fontsize=10)
    ax_lam.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


# =====================================================================================
# The robust certificate's sets with the states a sweep visited (Fig. 4, redrawn)
# =====================================================================================
def replay_rows(results_dir, last_episodes: int = 50, fields: Sequence[str] = ("obs",),
                episode_steps: int | None = None) -> dict[float, dict[str, np.ndarray]]:
    """``{lam: {field: [N, ...]}}``: the last ``last_episodes`` episodes' transitions
    (``corerl_jax.learners.replay.Transition`` fields) of every fixed-lambda run, from the
    replay buffers of the sweep's newest checkpoint; ``{}`` without a checkpoint,
    ``probes.npz`` (the lambdas) or a replay buffer (PPO/TRPO)."""
    from corerl_jax.runtime import checkpoint
    from envs_jax import cartpole

    results_dir = Path(results_dir)
    probes = results_dir / "probes.npz"
    step = checkpoint.latest_step(results_dir)
    if step is None or not probes.is_file():
        return {}
    state = checkpoint.read_state(results_dir, step)
    buf = state.get("buffer") if isinstance(state, Mapping) else None
    if not isinstance(buf, Mapping) or "data" not in buf:
        return {}
    data = {f: np.asarray(buf["data"][f], np.float64) for f in fields}  # [G, capacity, ...]
    ptr = np.asarray(buf["ptr"]).astype(np.int64).ravel()
    size = np.asarray(buf["size"]).astype(np.int64).ravel()
    with np.load(probes) as z:
        lams = np.asarray(z["lam"], np.float64)
    n_runs = ptr.size - ptr.size % lams.size
    seeds = n_runs // lams.size
    steps = (episode_steps or cartpole.EPISODE_STEPS) * int(last_episodes)
    out: dict[float, dict[str, list[np.ndarray]]] = {}
    for g in range(n_runs):
        lam = float(lams[g // seeds])
        if not math.isfinite(lam):
            continue  # adaptive variants: lambda varies
        k = int(min(steps, size[g]))
        for f, arr in data.items():
            idx = (ptr[g] - 1 - np.arange(k)) % arr.shape[1]
            out.setdefault(lam, {}).setdefault(f, []).append(arr[g, idx])
    return {lam: {f: np.concatenate(v) for f, v in d.items()} for lam, d in sorted(out.items())}


def visited_states(results_dir, last_episodes: int = 50,
                   episode_steps: int | None = None) -> dict[float, np.ndarray]:
    """States ``{lam: [N, 4]}`` visited in the last ``last_episodes`` episodes of every
    fixed-lambda run of a DDPG sweep (:func:`replay_rows`' ``obs``); ``{}`` if unavailable."""
    rows = replay_rows(results_dir, last_episodes, ("obs",), episode_steps)
    return {lam: d["obs"] for lam, d in rows.items()}


def in_certified_set(cert, states, strict: bool = False) -> np.ndarray:
    """Membership ``[N]`` of ``states [N, 4]`` in the ellipsoid, or in the TRUE plant's
    cell's set (the plant a sweep trains on); ``strict``: with a 1e-9 tolerance."""
    if hasattr(cert, "cells"):
        return cert.cell_of(0.0).contains_many(states)
    v = np.einsum("ni,ij,nj->n", states, cert.P, states)
    return v <= cert.level * (1 + 1e-9) if strict else v <= cert.level


def outline(cert, idx: Sequence[int]) -> np.ndarray:
    """Boundary ``[2, n]`` of a certificate's set projected on coordinates ``idx``: the
    ellipse, or the true plant's cell's zonotope (a polygon)."""
    if hasattr(cert, "cells"):
        return cert.cell_of(0.0).polygon(idx)
    return _ellipse_2d(cert.P, cert.level, idx)


def certificate_on_data(cert, rows: Mapping[str, np.ndarray], u_max: float) -> dict[str, Any]:
    """The certificate against real transitions (:func:`replay_rows`): how many start
    inside, how many of those leave, and how many leavers had a learner action outside
    ``+-u_max`` (exploration noise, which the certificate does not cover)."""
    s, s1 = rows["obs"], rows["next_obs"]
    u = np.abs(np.reshape(rows["u_rl"], (len(s), -1))).max(axis=1)
    inside = in_certified_set(cert, s)
    left = inside.copy()
    left[inside] = ~in_certified_set(cert, s1[inside], strict=True)
    return {"n": len(s), "inside": int(inside.sum()), "left": int(left.sum()),
            "left_with_u_rl_out_of_bounds": int((left & (u > u_max)).sum()),
            "inside_u_rl_out_of_bounds": int((inside & (u > u_max)).sum())}


def _ellipse_2d(P, level: float, idx: Sequence[int], n: int = 200) -> np.ndarray:
    """Boundary ``[2, n]`` of the projection of ``{s' P s <= level}`` on coordinates idx."""
    W = np.linalg.inv(np.asarray(P, np.float64))[np.ix_(idx, idx)]
    L = np.linalg.cholesky(W)
    t = np.linspace(0.0, 2 * np.pi, n)
    return math.sqrt(level) * (L @ np.stack([np.cos(t), np.sin(t)]))


def plot_certified_sets(robust, path, visited: Mapping[float, np.ndarray] | None = None,
                        adversary: Sequence[Mapping[str, Any] | None] | None = None,
                        paper_theta_bound: Mapping[float, float] | None = None) -> Path:
    """Fig. 4 redrawn as a PNG: each certified set of ``robust`` (a ``RobustResult``) on
    (theta, theta_dot) and (x, x_dot) with the ``visited`` states, and per lambda the
    certified |theta| bound against the adversary's, the visited and the Theorem-2 ones."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    visited = dict(visited or {})
    certs = robust.primaries if hasattr(robust, "primaries") else robust.certificates
    fig = Figure(figsize=(15.5, 4.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax_th, ax_x, ax_b = fig.subplots(1, 3)
    for i, c in enumerate(certs):
        color = _COLORS[i % len(_COLORS)]
        pts = visited.get(c.lam)
        for ax, idx in ((ax_th, [THETA_INDEX, 3]), (ax_x, [X_INDEX, 1])):
            if not c.certified:  # no set: its states are summarized in the right panel
                continue
            if pts is not None and len(pts):
                sub = pts[:: max(1, len(pts) // 4000)]
                ax.plot(sub[:, idx[0]], sub[:, idx[1]], ".", color=color, ms=1.5, alpha=0.35)
            y = outline(c, idx)
            ax.plot(y[0], y[1], color=color, lw=1.8, label=rf"$\lambda = {c.lam:g}$")
    ax_th.set_xlabel(r"$\theta$ (rad)")
    ax_th.set_ylabel(r"$\dot\theta$ (rad/s)")
    ax_x.set_xlabel(r"$x$ (m)")
    ax_x.set_ylabel(r"$\dot x$ (m/s)")
    # Frame the certified sets; visited states far outside are clipped, and said so.
    for ax, idx in ((ax_th, [THETA_INDEX, 3]), (ax_x, [X_INDEX, 1])):
        ext = [np.asarray(c.bounds)[idx] for c in certs if c.certified]
        if ext:
            lim = 1.6 * np.max(ext, axis=0)
            ax.set_xlim(-lim[0], lim[0])
            ax.set_ylim(-lim[1], lim[1])
        ax.axhline(0, color="0.8", lw=0.5)
        ax.axvline(0, color="0.8", lw=0.5)
        ax.legend(fontsize=7, loc="upper right")
    none = [f"{c.lam:g}" for c in certs if not c.certified]
    note = "" if visited else " (no visited states: no DDPG checkpoint)"
    if none:
        note += f"\nnot certified: $\\lambda$ = {', '.join(none)}"
    ax_th.set_title(r"certified sets on $(\theta, \dot\theta)$; dots: late-episode states"
                    + note, fontsize=9)
    ax_x.set_title(r"certified sets on $(x, \dot x)$", fontsize=9)

    xi = np.arange(len(certs), dtype=float)
    tb = [c.theta_bound if c.certified else np.nan for c in certs]
    ax_b.plot(xi, tb, "o-", color="#1f77b4", lw=2, label=r"certified $|\theta|$ bound")
    common = [] if certs is robust.certificates else robust.certificates
    if any(c.certified for c in common):
        ax_b.plot(xi, [c.theta_bound if c.certified else np.nan for c in common], "o:",
                  color="#9467bd", label="one ellipsoid for all plants (also switching)")
    if adversary is not None:
        for key, mk, name in (("theta_max", "v", "adversary from the boundary"),
                              ("theta_reachable", "^", "from the origin, one plant"),
                              ("theta_reachable_switching", "s",
                               "from the origin, plant switching")):
            ys = [np.nan if a is None or a.get(key) is None else a[key] for a in adversary]
            ax_b.plot(xi, ys, mk + "--", color="#d62728", label=name)
    vis = [float(np.abs(visited[c.lam][:, THETA_INDEX]).max()) if c.lam in visited
           and len(visited[c.lam]) else np.nan for c in certs]
    if np.any(np.isfinite(vis)):
        ax_b.plot(xi, vis, "s:", color="#2ca02c", label=r"max $|\theta|$ visited (late ep.)")
    if paper_theta_bound:
        ax_b.plot(xi, [paper_theta_bound.get(c.lam, np.nan) for c in certs], "x:",
                  color="0.4", label="paper's Theorem 2 bound")
    for i, c in enumerate(certs):
        if not c.certified:
            ax_b.annotate("not\ncertified", (xi[i], 0.04), xycoords=("data", "axes fraction"),
                          ha="center", fontsize=8, color="red")
    ax_b.axhline(0.5, color="0.6", lw=0.8, ls="--", label=r"initial $|\theta_0| \leq 0.5$")
    ax_b.set_yscale("log")
    ax_b.set_xticks(xi, [f"{c.lam:g}" for c in certs])
    ax_b.set_xlim(-0.5, len(certs) - 0.5)
    ax_b.set_xlabel(r"regularization weight $\lambda$")
    ax_b.set_ylabel(r"$|\theta|$ (rad)")
    ax_b.set_title("robust certificate vs adversary and learning", fontsize=9)
    ax_b.legend(fontsize=7, loc="upper right")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def plot_sweep(cols: Mapping[str, Any], results_dir, path=None, adversary: bool = True,
               last_episodes: int = 50) -> Path:
    """Fig. 4 for a cartpole sweep folder by :func:`plot_certified_sets` (default
    ``DIR/stability.png``): the robust certificates at its fixed lambdas (with the
    ``adversary``'s report) and its late states; ``ValueError`` without a fixed lambda."""
    from corerl_jax.stability.cli import run_robust

    groups = _run_maxima(cols)
    if not groups:
        raise ValueError("plot_sweep: no fixed-lambda variant in the results")
    robust = run_robust([g["lam"] for g in groups], adversary=adversary)
    results_dir = Path(results_dir)
    visited = visited_states(results_dir, last_episodes)
    return plot_certified_sets(robust, path or results_dir / "stability.png", visited,
                               adversary=robust.adversary)
