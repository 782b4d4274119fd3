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
# # 02 · The λ trade-off: bias against variance
#
# The paper's central claim (section 4, Fig. 3b): regularising with a prior
# **reduces the variance** of learning (Theorem 1: the policy's variance scales by
# (1/(1+λ))²) at the price of a **bias** towards the prior. So performance is best
# at an intermediate λ, and the adaptive rule λ_t = λ_max (1 − exp(−C |δ_{t−1}|)),
# which leans on the prior when the critic's TD error δ is large, should be among the
# best. This notebook measures the trade-off with DDPG, looks at what the adaptive
# rule does, and repeats the study with PPO and TRPO.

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
# then the imports. Outputs go to runs/notebooks/02_lambda_tradeoff/ in the working directory
# (or to $CORERL_NOTEBOOK_OUT/02_lambda_tradeoff/ when that is set, as the tests do).
from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])

import dataclasses

import jax
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, Markdown, display

import corerl_jax
from corerl_jax import config
from corerl_jax.outputs import results, stats
from corerl_jax.variants import Variant, adaptive_rows

OUT = Path(os.environ.get("CORERL_NOTEBOOK_OUT") or "runs/notebooks") / "02_lambda_tradeoff"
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
# ## DDPG across λ
#
# Fast mode: 3 seeds × λ ∈ {0, 2, 8} + adaptive, 150 episodes, the CPU config's
# 64-64 networks. `FAST = False`: the paper's `configs/cartpole_ddpg.yaml`.

# %%
if FAST:
    ddpg_cfg = config.load("cartpole_ddpg_cpu")
    ddpg_cfg = dataclasses.replace(
        ddpg_cfg, sweep=dataclasses.replace(ddpg_cfg.sweep, seeds=3, lams=(0.0, 2.0, 8.0),
                                            episodes=150, chunk_episodes=25))
else:
    ddpg_cfg = config.load("cartpole_ddpg")
ddpg = run_sweep(ddpg_cfg, OUT / "ddpg")

# %% [markdown]
# **Fig. 3b.** Left: the final improvement over the prior (mean of each seed's last
# 10 % of episodes; error bars: std across seeds). Right: the std of the improvement
# over *all* episodes of *all* seeds, the paper's measure of variance. What the
# paper reports: the variance falls monotonically with λ; performance peaks at an
# intermediate λ (≈ 4 on the cartpole); adaptive λ is among the best. The CPU study
# (benchmarks/reports/cartpole_ddpg.md) reproduces the first two (best λ between 2
# and 4) and finds adaptive mid-pack. With fast mode's 150 episodes λ = 0 has not
# learned to hold the pole at all, so expect its variance to be orders of magnitude
# above the others (the right panel switches to a log scale).

# %%
display(Image(filename=str(OUT / "ddpg" / "lambda_tradeoff.png")))
display(Image(filename=str(OUT / "ddpg" / "improvement.png")))
plot_means(ddpg)
display(Markdown(stats.summary_markdown(stats.summarize(ddpg))))

# %% [markdown]
# ## What the adaptive λ does
#
# The `lam_mean` column is the mean λ over an episode's steps. During the warm-up
# (`warmup_episodes`, 50 for DDPG) λ is the constant `lam_warmup` = 10; afterwards it
# follows the TD error: near λ_max = 15 when the critic is badly wrong, lower as
# the critic's errors shrink. On the cartpole the per-step rewards are −10 to −50
# and the TD errors stay sizeable: after the warm-up the episode means jump between
# a few and λ_max from one episode to the next and average about 9, so adaptive λ
# behaves much like a fixed λ ≈ 9 (the CPU report discusses this). The paper's
# runs were longer (1500 episodes, 400-300 networks), leaving the critic time to
# become accurate.

# %%
eps, lam_seeds = seed_episode(ddpg, adaptive_rows(ddpg), "lam_mean")
fig, ax = plt.subplots(figsize=(7, 3.6))
ax.plot(eps, lam_seeds.T, color="tab:red", alpha=0.35, lw=1)
ax.plot(eps, lam_seeds.mean(0), color="tab:red", lw=2, label="adaptive λ, mean over seeds")
ax.axhline(ddpg_cfg.mixing.lam_max, color="k", ls="--", lw=1, label="λ_max")
ax.axvline(ddpg_cfg.mixing.warmup_episodes, color="k", ls=":", lw=1, label="end of warm-up")
ax.set_xlabel("episode"); ax.set_ylabel("mean λ over the episode"); ax.grid(alpha=0.3)
ax.set_title("DDPG: the adaptive weight during training"); ax.legend(fontsize=8)
plt.show()

# %% [markdown]
# ## DDPG vs PPO vs TRPO
#
# CORE-RL is learner-agnostic: the paper also regularised PPO and TRPO. The same
# sweep machinery runs them (`algo: ppo | trpo`, docs/learners.md). On-policy
# learners need many more episodes than DDPG (one update per batch of `n_envs`
# episodes), so each gets its own budget. Fast mode: 2 seeds, the same λ values,
# 600 episodes (60 updates of 10 episodes) from `configs/cartpole_{ppo,trpo}_cpu.yaml`
# (which run 3000). Expect PPO and TRPO to be far from converged: their λ = 0 stays
# thousands below the prior, while the regularised variants stay within tens of the
# prior's return from the first episode on, because the mixed policy inherits the
# prior's behaviour. `FAST = False`: `configs/cartpole_{ppo,trpo}.yaml`, the reference
# scripts' settings (20 000 and 40 000 episodes).

# %%
onpolicy = {}
for algo in ("ppo", "trpo"):
    if FAST:
        c = config.load(f"cartpole_{algo}_cpu")
        c = dataclasses.replace(
            c, sweep=dataclasses.replace(c.sweep, seeds=2, lams=(0.0, 2.0, 8.0),
                                         episodes=600, chunk_episodes=200))
    else:
        c = config.load(f"cartpole_{algo}")
    onpolicy[algo] = run_sweep(c, OUT / algo)

# %% [markdown]
# Final improvement (symlog scale) and all-episode std per variant for the three
# learners (adaptive at the right). For every learner the variance falls by orders
# of magnitude as λ grows — that part of the argument does not depend on the
# learner — while which λ performs best depends on how far each learner got in its
# budget: in fast mode, DDPG's λ = 2 is the only variant clearly above the prior.

# %%
studies = {"DDPG": ddpg, "PPO": onpolicy["ppo"], "TRPO": onpolicy["trpo"]}
fig, (ax_p, ax_v) = plt.subplots(1, 2, figsize=(12, 4))
for k, (label, cols) in enumerate(studies.items()):
    s = stats.summarize(cols)
    names = [r["variant"] for r in s]
    x = np.arange(len(s)) + (k - 1) * 0.12
    ax_p.errorbar(x, [r["final_mean_improvement"] for r in s],
                  yerr=[r["final_std_across_seeds"] for r in s], marker="o", capsize=3,
                  ls="none", label=f"{label} ({s[0]['n_episodes']} episodes)")
    ax_v.plot(x, [r["all_episode_std"] for r in s], marker="s", ls="none", label=label)
for ax in (ax_p, ax_v):
    ax.set_xticks(np.arange(len(names)), names); ax.grid(alpha=0.3)
    ax.set_xlabel("variant")
ax_p.axhline(0, color="k", ls="--", lw=1)
ax_p.set_yscale("symlog", linthresh=100)
ax_p.set_ylabel("final improvement over prior (symlog)")
ax_v.set_yscale("log"); ax_v.set_ylabel("std of improvement, all episodes")
ax_p.legend(fontsize=8); ax_v.legend(fontsize=8)
fig.suptitle("CORE-RL with three learners on the cartpole")
plt.show()
for label, cols in studies.items():
    table = stats.summary_markdown(stats.summarize(cols))
    display(Markdown(f"**{label}**\n\n{table}"))

# %% [markdown]
# Each study's own figures are in `runs/notebooks/02_lambda_tradeoff/<learner>/`
# (`improvement.png`, `lambda_tradeoff.png`); e.g. PPO's:

# %%
display(Image(filename=str(OUT / "ppo" / "improvement.png")))
