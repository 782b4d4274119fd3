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
# # 05 · How bad can a control prior be? The prior's quality as a sweep axis
#
# The paper ends with an open question: how wrong can a control prior be and still
# help the learner? Here the prior's own quality becomes one more axis of the sweep.
# The cartpole's H∞ prior is synthesized from a crude model whose masses and pole
# length are off by `prior.model_error` (0: the true linearization; 0.6: the paper's
# crude model; 1.5: a prior that no longer stabilizes the true plant on its own).
# One sweep over model error × λ × seeds, in **one** compiled program, then
# `summary.csv` with bootstrap confidence intervals, the heatmaps, and how to read
# them. The full study is benchmarks/reports/prior_quality.md.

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
# then the imports. Outputs go to runs/notebooks/05_prior_quality/ in the working directory
# (or to $CORERL_NOTEBOOK_OUT/05_prior_quality/ when that is set, as the tests do).
from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])

import dataclasses

import jax
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, Markdown, display

import corerl_jax
from corerl_jax import config, sweep
from corerl_jax.outputs import results
from corerl_jax.variants import Variant

OUT = Path(os.environ.get("CORERL_NOTEBOOK_OUT") or "runs/notebooks") / "05_prior_quality"
OUT.mkdir(parents=True, exist_ok=True)
# %matplotlib inline
print(jax.devices())


# %%
def run_sweep(cfg, out_dir):
    """Run a sweep (one compiled program) into out_dir: results.csv, summary.csv, figures."""
    res = corerl_jax.run(cfg, out=out_dir, overwrite=True)
    m = res.meta
    print(f"compiled in {m['compile_seconds']:.0f} s, ran in {m['run_seconds']:.0f} s"
          f" ({m['env_steps_per_second']:,.0f} env steps/s) -> {out_dir.name}/")
    return results.read_csv(out_dir)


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
# ## The priors alone
#
# One prior per model error, each synthesized on the host from its own crude model
# (`corerl_jax/priors/cartpole.py`). On the *true* cartpole: the spectral radius of
# the linearized closed loop (< 1: locally stable), whether it passes
# `check_stabilizes` (upright and converging from 189 initial states, docs/priors.md),
# and its mean return over 100-step episodes. The return degrades slowly with the
# error; stability is lost somewhere between 0.6 and 1.5.

# %%
from corerl_jax.outputs import stats
from corerl_jax.priors import cartpole as cartpole_priors
from envs_jax import cartpole

MODEL_ERRORS = (0.0, 0.6, 1.5) if FAST else (0.0, 0.3, 0.6, 1.0, 1.5, 2.5)
true = cartpole.Params()
x0s = jax.vmap(cartpole.sample_initial_state)(jax.random.split(jax.random.PRNGKey(1), 200))
rows = ["| model error | closed-loop radius (true plant) | stabilizes | return |",
        "|---:|---:|:---:|---:|"]
for me in MODEL_ERRORS:
    prior = cartpole_priors.cartpole_prior("hinf", model_error=me)
    rep = cartpole_priors.check_stabilizes(prior)
    ret = float(cartpole_priors.evaluate_prior(prior, true, x0s).mean())
    rows.append(f"| {me:g} | {rep.closed_loop_radius:.3f} | {'yes' if rep.ok else 'no'} |"
                f" {ret:.0f} |")
display(Markdown("\n".join(rows)))

# %% [markdown]
# ## One sweep over the prior's model error
#
# A grid axis is a config entry, `sweep.axes: {prior.model_error: [0, 0.6, 1.5]}`, or
# on the command line
#
#     corerl-sweep cartpole_ddpg_cpu \
#         --grid prior.model_error=0,0.6,1.5 --out runs/prior_quality
#
# The grid is axis values × variants (fixed λ values and adaptive) × seeds. Each
# value's prior is built on the host before anything compiles (a value that cannot
# be built is refused, naming it); the priors are stacked into one pytree and
# indexed per run inside the program, so there is still one compilation. Run *i* of
# every cell uses the same random keys (paired seeds). The same works for any traced
# hyperparameter of the learner, e.g. `--grid ddpg.actor_lr=1e-4,1e-3`.
#
# Fast mode: model error {0, 0.6, 1.5} × λ ∈ {0, 2, 8} + adaptive × 2 seeds, 100
# episodes. `FAST = False`: six model errors, the CPU config's λ ∈ {0, 1, 2, 4, 8, 16}
# + adaptive, 6 seeds and 400 episodes (on a GPU; about an hour on 2 CPU cores).

# %%
cfg = config.load("cartpole_ddpg_cpu")
axes = {"prior.model_error": MODEL_ERRORS}
if FAST:
    cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(
        cfg.sweep, seeds=2, lams=(0.0, 2.0, 8.0), episodes=100, chunk_episodes=25,
        axes=axes))
else:
    cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, seeds=6, axes=axes))
cols = run_sweep(cfg, OUT / "sweep")
print(f"results.csv: {len(cols['episode'])} rows (model errors x variants x seeds x"
      f" episodes), axis column(s): {[k for k in cols if '.' in k]}")

# %% [markdown]
# ## summary.csv: one row per cell, with 95 % bootstrap intervals
#
# `summary.csv` sits beside `results.csv`, one row per grid cell (axis values ×
# variant). Every number comes with a 95 % percentile-bootstrap interval over seeds
# (2000 resamples, stratified within the cell, fixed seed: the intervals are
# reproducible; `corerl_jax/outputs/stats.py`):
#
# - `final_mean`: the improvement over the prior of the **same** model error, averaged
#   over each seed's last 10 % of episodes, then over seeds; `final_iqm`: the
#   interquartile mean of the same per-seed numbers (robust to one bad seed);
# - `all_episode_std`: the spread of the improvement over all episodes of all seeds
#   (the paper's measure of variance);
# - `poi_vs_lam0` and `poi_vs_prior`: the probability that a random seed of this cell
#   ends above a random seed of λ = 0 at the same model error, or above the prior
#   (0.5: no difference; ties count one half).
#
# The table below is that file read back. With fast mode's 2 seeds an interval is
# only the range of two values: use 5 or more seeds before believing one.

# %%
import csv


def read_summary(path):
    """summary.csv as a list of dicts: numbers as int or float (empty cell: NaN)."""
    def number(v):
        for kind in (int, float):
            try:
                return kind(v) if v != "" else float("nan")
            except ValueError:
                pass
        return v
    with open(path, newline="") as f:
        return [{k: number(v) for k, v in row.items()} for row in csv.DictReader(f)]


summary = read_summary(OUT / "sweep" / "summary.csv")
print("columns:", ", ".join(summary[0]))
display(Markdown(stats.markdown_table(summary)))

# %% [markdown]
# The sweep prints the same numbers as a compact table at the end, followed by a
# **λ recommendation** per model error: the fixed λ whose final improvement has the
# highest *lower* 95 % bound (a λ that is good on average but sometimes bad loses to
# one that is reliably good), with adaptive λ's bound beside it for comparison.

# %%
print(stats.format_table(stats.cell_summary(cols)))

# %% [markdown]
# ## The prior-quality figures
#
# `heatmap_prior.model_error.png` (drawn when a sweep has one axis): left, the final
# improvement of each fixed λ (rows) at each model error (columns); middle, the
# all-episode spread; right, the recommended λ against the model error. Read it
# column by column: every column has its own prior, so a column says which λ helps
# *that* prior most. λ = 0 (plain DDPG) never uses the prior, so its returns are the
# same in every column and its row shows how far the learner alone gets. It is often
# orders of magnitude worse than the rest, so the colour scale spans the λ > 0 rows
# only: the λ = 0 cells are clipped to the end of the scale and keep their true value
# as text.
# The spread falls with λ in every column (Theorem 1: the variance scales with
# (1/(1+λ))²).
#
# `axis_prior.model_error.png`: the same final improvement and spread as lines
# against the model error, one per variant, with the bootstrap bands shaded. A line
# above 0 whose band stays above 0 is a variant that reliably beats its prior.

# %%
display(Image(filename=str(OUT / "sweep" / "heatmap_prior.model_error.png")))
display(Image(filename=str(OUT / "sweep" / "axis_prior.model_error.png")))

# %% [markdown]
# The usual Fig. 3 figures are drawn per axis point (`improvement_prior.model_error=0.6.png`,
# `lambda_tradeoff_prior.model_error=0.6.png`, ...), e.g. the worst prior's:

# %%
worst = f"prior.model_error={MODEL_ERRORS[-1]:g}"
display(Image(filename=str(OUT / "sweep" / f"lambda_tradeoff_{worst}.png")))

# %% [markdown]
# ## A value that cannot be built
#
# A prior that cannot be synthesized at some value fails before anything compiles,
# with a message naming the value (here a relative error of −1.5: negative masses).

# %%
bad = dataclasses.replace(cfg, sweep=dataclasses.replace(
    cfg.sweep, axes={"prior.model_error": (0.0, -1.5)}))
try:
    sweep.run(config.validate(bad))
except config.ConfigError as e:
    print("ConfigError:", e)

# %% [markdown]
# ## What the full study found
#
# benchmarks/reports/prior_quality.md runs model error {0, 0.6, 1.5} × λ ∈ {0, 1, 2,
# 4, 8, 16} + adaptive × 6 seeds for 200 episodes as one program (126 runs). In
# short: the prior helps up to the worst value tested, 1.5, where it no longer
# stabilizes the true plant on its own (every λ ≥ 1 ends some 27 000 above plain
# DDPG); the recommended λ falls from 4 (exact model) to 2 (0.6 and 1.5); and
# adaptive λ leans *more* on a worse prior (its mean λ rises from 8.8 to 9.5), ending
# at the prior's own level. Fast mode's 100 episodes and 2 seeds are too few to
# reproduce those numbers; the shape of the heatmap (λ = 0 far below, the spread
# falling with λ) shows already.
