# ---
# jupyter:
#   jupytext:
#     text_representation:
#       extension: .py
#       format_name: percent
#       format_version: '1.3'
#       jupytext_version: 1.19.8
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 03 · Stability: a certified invariant set, Theorem 2, and Theorem 1
#
# Two theoretical results of the paper, checked against training runs:
#
# * **Theorem 2** (section 5): with an H∞ prior, the mixed policy keeps the state
#   inside a set S_st(λ) that shrinks as λ grows — a stability guarantee *during*
#   learning. The paper's Fig. 4 compares that set with the largest deviation
#   max |θ| reached while learning. For this project's prior the paper's bound is
#   vacuous (thousands of radians), so the notebook starts with a **robust
#   certificate** that is not: invariant sets for every plant between the crude
#   model and the true cartpole, every learner action within the bounds, with the
#   prior's saturation, attacked by an adversary on the nonlinear simulator.
# * **Theorem 1** (section 4): across training runs, the variance of the mixed
#   policy is (1/(1+λ))² times the variance of the RL policy.
#
# `corerl_jax/stability/` computes both sets (docs/stability.md has the derivations,
# every assumption and what is and is not proven); `corerl_jax/outputs/variance.py`
# measures the variance of the mixed action across seeds at fixed probe states.

# %% [markdown]
# ## Set-up
#
# **In Colab** (or any fresh runtime) the cell below installs the package by name from
# PyPI, `pip install corerl-jax`, with every config inside it: the notebook needs
# nothing else from the repository. Where `corerl_jax` is importable already (after the
# README's set-up) it installs nothing. On a GPU runtime (*Runtime → Change runtime
# type*) install `"corerl-jax[cuda]"` instead, before the first run.

# %%
# Install corerl-jax by name where it is not importable (Colab); elsewhere a no-op.
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

if importlib.util.find_spec("corerl_jax") is None:
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "corerl-jax"], check=True)
IN_COLAB = "google.colab" in sys.modules

# %%
FAST = True  # True: tiny grids, a few minutes on a 2-core CPU. False: paper scale (GPU).

# %% [markdown]
# `FAST = True` shrinks every run (fewer seeds, λ values and episodes, as each cell says)
# so that the whole notebook runs top to bottom on a 2-core CPU in a few minutes; the
# curves are then short and noisy, and the markdown says what to expect at paper scale.
# `FAST = False` uses the paper-settings configs unchanged (`corerl-sweep --list-configs`): hours on a CPU,
# minutes to an hour on one GPU.

# %%
# One XLA device per CPU core (must run before jax is imported; no effect on a GPU),
# then the imports. Outputs go to runs/notebooks/03_stability/ in the working directory
# (or to $CORERL_NOTEBOOK_OUT/03_stability/ when that is set, as the tests do).
from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])

import dataclasses

import jax
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, Markdown, display

import corerl_jax
from corerl_jax import config
from corerl_jax.outputs import results
from corerl_jax.variants import Variant, fixed_rows

OUT = Path(os.environ.get("CORERL_NOTEBOOK_OUT") or "runs/notebooks") / "03_stability"
OUT.mkdir(parents=True, exist_ok=True)
# %matplotlib inline
print(jax.devices())


# %%
def seed_episode(cols, mask, column):
    """(episodes [E], values [S, E]) of one column for the rows in mask (NaN if missing)."""
    seeds, eps = np.unique(cols["seed"][mask]), np.unique(cols["episode"][mask])
    m = np.full((len(seeds), len(eps)), np.nan)
    m[np.searchsorted(seeds, cols["seed"][mask]),
      np.searchsorted(eps, cols["episode"][mask])] = cols[column][mask]
    return eps, m


def plot_means(cols, skip=("lam=0",), title="zoomed in: means over seeds, without λ = 0"):
    """The improvement curves (mean over seeds, smoothed as in improvement.png) of every
    variant but those in skip: plain DDPG's thousands below the prior squash the rest."""
    from corerl_jax.outputs import plot

    cols = results.exclude_diverged(cols)
    window = plot.auto_smooth_window(len(np.unique(cols["episode"])))
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for info in results.variant_order(cols):
        if info["variant"] not in skip:
            eps, m = seed_episode(cols, cols["variant"] == info["variant"], "improvement")
            ax.plot(eps, np.nanmean(plot.moving_average(m, window), axis=0),
                    ls="--" if Variant.from_record(info).is_adaptive else "-",
                    label=plot.variant_label(info))
    ax.axhline(0, color="k", ls=(0, (4, 3)), lw=1, label="prior")
    ax.set_xlabel("episode"); ax.set_ylabel("improvement over prior"); ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10); ax.legend(fontsize=8, loc="lower right")
    plt.show()


# %% [markdown]
# ## A sweep over fixed λ
#
# Both checks compare fixed λ values, and Theorem 1's ratio needs λ = 0. Fast mode:
# DDPG, 3 seeds × λ ∈ {0, 1, 4, 16}, no adaptive variant, 150 episodes.
# `FAST = False`: the paper's grid (`configs/cartpole_ddpg.yaml` without adaptive).

# %%
if FAST:
    cfg = config.load("cartpole_ddpg_cpu")
    cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(
        cfg.sweep, seeds=3, lams=(0.0, 1.0, 4.0, 16.0), adaptive=False,
        episodes=150, chunk_episodes=25))
else:
    cfg = config.load("cartpole_ddpg")
    cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, adaptive=False))
# run with out_dir: the checkpoints keep the replay buffers (the visited states)
res = corerl_jax.run(cfg, out=OUT, overwrite=True)
print(f"ran in {res.meta['run_seconds']:.0f} s -> {OUT.name}/")
cols = results.read_csv(OUT)
lams = sorted({float(v) for v in cols["lam"][fixed_rows(cols)]})

# %% [markdown]
# ## A robust certificate
#
# The plant is unknown: somewhere between the true cartpole and the crude model the
# prior was designed on (masses and pole length ×1 to ×1.6). `cartpole_robust` cuts
# that family into 32 cells and finds, for each cell, a convex set (a zonotope) that
# no learner action sequence within ±10 N can leave, for any plant of the cell, under
# the executed action clip((u_rl + λ clip(Ks))/(1+λ)) and the true sin/cos dynamics.
# Everything but the nominal closed loop of the cell (the learner's share, the
# prior's dead zone, the plant error, the nonlinearity) is a bounded disturbance, and
# the set is the peak-to-peak reach of that loop, sized by a verified fixed point.
# Whatever the real plant, its cell's set is invariant, so from the origin |θ| never
# exceeds the largest cell bound. It also looks for ONE ellipsoid for the whole
# family (a stronger claim that even survives a plant that switches every step); that
# exists only for large λ.
#
# The adversary then searches learner action sequences by gradient ascent and greedy
# bang-bang rules on the nonlinear simulator, from states on each set's boundary,
# and checks the states it reaches with the set's exact gauge: it must not get out.
# From the origin it measures how tight the bound is, over 1000 steps with one plant
# of the family at a time (the physical worst case: what it reaches lies in the
# plant's cell set). At λ = 0 the learner has full authority, and at λ = 1 it can
# cancel the saturated prior: not certified. About a minute.

# %%
from corerl_jax import stability
from corerl_jax.stability.cli import run_robust

robust = run_robust(lams)
rows = ["| λ | certified | θ bound (rad) | x bound (m) | adversary max gauge |"
        " \\|θ\\| from the origin, one plant | bound / reach |"
        " one ellipsoid: θ bound |",
        "|---|:---:|---:|---:|---:|---:|---:|---:|"]
f = lambda v: "–" if v is None else f"{v:.4g}"  # noqa: E731
for c, e, a in zip(robust.primaries, robust.certificates, robust.adversary):
    ratio = (c.theta_bound / a["theta_reachable"]
             if c.certified and a and a["theta_reachable"] else None)
    rows.append(f"| {c.lam:g} | {'yes' if c.certified else 'no'} | {f(c.theta_bound)} |"
                f" {f(c.x_bound)} | {f(a and a['level_ratio_max'])} |"
                f" {f(a and a['theta_reachable'])} | {f(ratio)} |"
                f" {f(e.theta_bound)} |")
display(Markdown("\n".join(rows)))
for c in robust.primaries:
    if not c.certified:
        print(f"λ = {c.lam:g}: not certified: {c.reason}")

# %% [markdown]
# **Fig. 4, redrawn.** The certified sets on (θ, θ̇) and (x, ẋ), with the states of
# the last 50 episodes of each run on top (read from the replay buffers of the
# sweep's last checkpoint); right, the bounds against λ. Learning starts from
# |θ0| ≤ 0.5 rad, outside every certified set: the certificate says nothing about
# those states (it is an invariant set, not a region of attraction), only that once
# inside, no admissible learner gets out.

# %%
replay = stability.replay_rows(OUT, fields=("obs", "next_obs", "u_rl"))
path = stability.plot_certified_sets(robust, OUT / "stability.png",
                                     {lam: d["obs"] for lam, d in replay.items()},
                                     adversary=robust.adversary)
display(Image(filename=str(path)))
for c in robust.primaries:
    if c.certified and c.lam in replay:
        print(f"λ = {c.lam:g}:", stability.certificate_on_data(c, replay[c.lam], 10.0))

# %% [markdown]
# ## Theorem 2 as the paper states it: the stability region
#
# `cartpole_stability(lams)` builds the H∞ design, estimates the model-error bound
# C_D = sup ‖d(s, a)‖ over the state box of the set C (dense sampling plus gradient
# ascent in JAX), takes C_π = 20 N (the largest possible ‖u_rl − u_prior‖) and
# evaluates the radii and the forward-invariant set {sᵀPs ≤ c(λ)} for each λ
# (about 10–30 s). The radius decreases with λ — the theorem's claim (c) — but
# weakly: as λ → ∞ the C_π term vanishes and the model-error term remains.

# %%
res = stability.cartpole_stability(lams)
c = res.constants
print(f"C_D = {c.C_D:.4f}, C_pi = {c.C_pi:g} N, sigma_m = {c.sigma_m:.3f},"
      f" ||P|| = {c.P_norm:,.0f}, rho_P = {c.rho_P:.6f}")
rows = ["| λ | r(λ) discrete | r_c(λ) paper formula | θ bound (rad) | x bound (m) |",
        "|---|---:|---:|---:|---:|"]
for i, lam in enumerate(res.lams):
    rows.append(f"| {lam:g} | {res.radius[i]:,.0f} | {res.radius_continuous[i]:,.0f} |"
                f" {res.theta_bound[i]:,.0f} | {res.x_bound[i]:,.0f} |")
display(Markdown("\n".join(rows)))

fig, ax = plt.subplots(figsize=(6.5, 3.6))
grid = np.linspace(0, max(lams), 100)
dense = stability.stability_region(c, grid)
ax.plot(grid, dense.radius, label="discrete r(λ) (tight)")
ax.plot(grid, dense.radius_simple, label="discrete r(λ) (simple bound)")
ax.plot(grid, dense.radius_continuous, label="paper's continuous formula r_c(λ)")
ax.set_yscale("log"); ax.set_xlabel("λ"); ax.set_ylabel("radius of the ball (‖s‖)")
ax.grid(alpha=0.3, which="both"); ax.legend(fontsize=8)
ax.set_title("Theorem 2: the region shrinks with λ")
plt.show()

# %% [markdown]
# ## The set against the maximum deviation during learning (paper Fig. 4)
#
# Every episode records `max_abs_theta` and `max_abs_x`, the largest |θ| and |x| of
# that episode. The table compares their maxima over all training episodes of all
# seeds with the invariant set's coordinate bounds; the figure is Fig. 4 (left: the
# set projected on (θ, x) and each run's maxima, log-log; right: the maxima against
# λ with the bounds). Read it with docs/stability.md's caveat: for this design the
# bounds are thousands of radians, far outside the box where the model-error bound
# holds, so "inside" is trivially true — the guarantee is **vacuous** here. The
# measured maxima still shrink with λ as in the paper: with λ ≥ 4 the pole never
# leans further than its initial angle (|θ0| ≤ 0.5 rad), with small λ it falls over
# in early episodes.

# %%
summary = stability.stability_summary(cols, res)
rows = ["| λ | max \\|θ\\| | θ bound | max \\|x\\| | x bound | inside |"
        " inside the box of C |", "|---|---:|---:|---:|---:|:---:|:---:|"]
for r in summary:
    rows.append(f"| {r['lam']:g} | {r['max_abs_theta']:.3g} | {r['theta_bound']:,.0f} |"
                f" {r['max_abs_x']:.3g} | {r['x_bound']:,.0f} | {r['inside']} |"
                f" {r['inside_box']} |")
display(Markdown("\n".join(rows)))
path = stability.plot_stability(cols, res, OUT / "stability_paper.png")
display(Image(filename=str(path)))

# %% [markdown]
# The deviation over training, per λ: the largest |θ| of each episode (maximum over
# seeds). The grey line is |θ| = 0.5 rad, the initial-angle range and the θ limit of
# the set C. Plain DDPG lets the pole swing over (|θ| of several rad) in almost
# every episode, λ = 1 in some early ones; for λ = 4 and λ = 16 the curves coincide
# (paired seeds start from the same states): the largest |θ| of the episode is its
# initial angle.

# %%
fig, ax = plt.subplots(figsize=(7, 3.8))
for lam in lams:
    m = fixed_rows(cols) & (cols["lam"] == lam)
    eps, th = seed_episode(cols, m, "max_abs_theta")
    ax.plot(eps, np.nanmax(th, axis=0), label=f"λ = {lam:g}", lw=1.2)
ax.axhline(0.5, color="0.5", ls="--", lw=1)
ax.set_yscale("log"); ax.set_xlabel("episode"); ax.set_ylabel("max |θ| (rad), worst seed")
ax.grid(alpha=0.3, which="both"); ax.legend(fontsize=8)
ax.set_title("Maximum deviation during learning")
plt.show()

# %% [markdown]
# ## Theorem 1: the variance of the mixed policy across seeds
#
# After every episode the sweep records the deterministic mixed action at 16 fixed
# probe states (`probes.npz`, `probe_u_mix [V, S, E, P, A]`). Across seeds the
# prior's share is identical, so if the RL policies of every λ spread alike, the
# variance of the mixed action is Var(u_rl)/(1+λ)², i.e. the ratio to λ = 0 is
# (1+λ)^−2 (dashed). The measured ratios fall with λ by orders of magnitude, as
# predicted, but not exactly along the line: the prediction assumes that the RL
# policies of every λ spread equally across seeds, and policies trained under
# different λ do not (nor are the clipped actions linear in u_rl). With 3 seeds
# (fast mode) each variance is a rough estimate.

# %%
from corerl_jax.outputs import variance

table = variance.scaling_table(variance.load_probes(OUT))
points = " | ".join(f"after ep. {e + 1}" for e in table["episodes"])
rows = [f"| λ | predicted | {points} |", "|---|---:|" + "---:|" * len(table["episodes"])]
for lam, pred, ratio in zip(table["lams"], table["predicted"], table["ratio"]):
    rows.append(f"| {lam:g} | {pred:.3g} | " + " | ".join(f"{v:.3g}" for v in ratio) + " |")
display(Markdown("\n".join(rows)))
display(Image(filename=str(OUT / "variance_scaling.png")))

# %% [markdown]
# From a shell: `python -m corerl_jax.stability --method robust --lams 0,1,2,4,8,16`
# prints the certificates (`--json`: one JSON object), `--method paper` the table of
# Theorem 2's radii and bounds; `python -m corerl_jax.outputs.plot DIR` redraws every figure
# of a sweep directory, `stability.png` (Fig. 4 redrawn) and `variance_scaling.png`
# included.
