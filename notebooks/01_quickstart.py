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
# # 01 · Quickstart: CORE-RL on the cartpole
#
# CORE-RL (Cheng, Verma, Orosz, Chaudhuri, Yue, Burdick, *Control Regularization for
# Reduced Variance Reinforcement Learning*, ICML 2019) mixes the action of a
# reinforcement learner with that of a **control prior** designed from a crude model
# of the system:
#
# $$u = \frac{1}{1+\lambda}\,u_{rl} + \frac{\lambda}{1+\lambda}\,u_{prior}(s).$$
#
# The larger λ, the closer the executed policy stays to the prior: less variance
# across training runs (Theorem 1), stability guarantees (Theorem 2), but a bias
# towards the prior's (sub-optimal) behaviour. In this notebook: the cartpole, its
# H∞ prior, one short sweep over λ, and the figure the paper's Fig. 3a shows.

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
# then the imports. Outputs go to runs/notebooks/01_quickstart/ in the working directory
# (or to $CORERL_NOTEBOOK_OUT/01_quickstart/ when that is set, as the tests do).
from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])

import jax
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, display

import corerl_jax
from corerl_jax.outputs import results
from corerl_jax.variants import Variant

OUT = Path(os.environ.get("CORERL_NOTEBOOK_OUT") or "runs/notebooks") / "01_quickstart"
OUT.mkdir(parents=True, exist_ok=True)
# %matplotlib inline
print(jax.devices())

# %% [markdown]
# ## The cartpole
#
# The paper's continuous cartpole (`envs_jax/cartpole.py`): state
# s = [x, ẋ, θ, θ̇] (m, m/s, rad, rad/s), action the force on the cart in N, clipped
# to ±10 N, Euler steps of τ = 0.02 s, 100 steps (2 s) per episode, reward
# −100|θ| − 2x² per step, initial θ ~ U(−0.5, 0.5) rad. The pole starts upright-ish
# and the task is to keep it up and the cart near 0: every return is ≤ 0.

# %%
import envs_jax
from envs_jax import cartpole

env = envs_jax.make("cartpole")
state = env.reset(jax.random.PRNGKey(0))
print("observation", state.obs, "| action bounds", env.action_low, env.action_high)
state = env.step(state, jax.numpy.array([1.0]))  # push the cart with 1 N for 20 ms
print("after one step", state.obs, "reward", float(state.reward))

# %% [markdown]
# ## The control prior
#
# The prior is an H∞ state-feedback law `u = clip(K s, ±10 N)` synthesised from a
# **crude** linear model whose masses and pole length are 60 % too large
# (`corerl_jax/priors/cartpole.py`, docs/priors.md). Below: the prior alone on the *true*
# cartpole from a few initial angles. It brings the pole back upright, slowly
# (the cart drifts for a while); that sluggishness is what the learner can improve.

# %%
from corerl_jax.priors import cartpole as cartpole_priors

prior = cartpole_priors.cartpole_prior("hinf")  # LinearPrior(K [1, 4], u_max [1])
print("K =", np.round(np.asarray(prior.K), 2), "(u = +K s)")

true = cartpole.Params()
thetas0 = [-0.5, -0.25, 0.1, 0.3, 0.5]
steps = 250  # 5 s: longer than an episode, to see it settle
fig, (ax_th, ax_x) = plt.subplots(1, 2, figsize=(11, 3.8))
for th0 in thetas0:
    x0 = np.array([0.0, 0.0, th0, 0.0], np.float32)
    xs, _ = cartpole_priors.cartpole_trajectory(prior, true, x0, steps=steps)
    t = true.tau * np.arange(1, steps + 1)
    ax_th.plot(t, xs[:, 2], label=f"θ0 = {th0:+.2f}")
    ax_x.plot(t, xs[:, 0])
for ax, what in ((ax_th, "θ (rad)"), (ax_x, "x (m)")):
    ax.axvline(cartpole.EPISODE_STEPS * true.tau, color="k", ls=":", lw=1)
    ax.set_xlabel("time (s)"); ax.set_ylabel(what); ax.grid(alpha=0.3)
ax_th.legend(fontsize=8); ax_th.set_title("H∞ prior alone: pole angle")
ax_x.set_title("cart position (dotted: end of a 100-step episode)")
plt.show()

x0s = jax.vmap(cartpole.sample_initial_state)(jax.random.split(jax.random.PRNGKey(1), 500))
returns = cartpole_priors.evaluate_prior(prior, true, x0s)
print(f"prior alone, 500 random initial states: return {float(returns.mean()):.0f}"
      f" ± {float(returns.std()):.0f} per 100-step episode")


# %% [markdown]
# ## One sweep: seeds × λ as one compiled program
#
# `corerl_jax.run(config, **overrides)` trains every (λ, seed) pair of the config at
# once: the grid is flattened, `vmap`ped, `jit`ted and sharded over the devices. Run *i*
# of every λ shares its random keys (same initial networks, states and noise), so the
# comparison between λ values is paired. The overrides take the command line's names
# (`seeds`, `lams`, `episodes`, ...; the YAML files stay as they are), and the call
# returns a `Results`: `res.results` and `res.summary` are results.csv and summary.csv
# as pandas DataFrames, and the figures are in `res.out_dir`. While it runs,
# results.csv already holds the finished chunks' rows (`corerl_jax.load(OUT)` reads
# them from another notebook, `python -m corerl_jax.outputs.plot OUT` draws them).
#
# In fast mode: DDPG with 64-64 networks, 2 seeds × λ ∈ {0, 4, 16} + adaptive λ,
# 150 episodes (the CPU config `configs/cartpole_ddpg_cpu.yaml` has 6 seeds,
# 6 λ values and 400 episodes). `FAST = False` runs `configs/cartpole_ddpg.yaml`,
# the paper's study: 400-300 networks, 6 seeds × λ ∈ {0, 1, 2, 4, 8, 16} +
# adaptive, 1500 episodes.

# %%
def run_sweep(config_path, out_dir, **overrides):
    """Run a sweep (one compiled program) with its outputs in out_dir; its Results."""
    res = corerl_jax.run(config_path, out=out_dir, overwrite=True, **overrides)
    m = res.meta
    print(f"compiled in {m['compile_seconds']:.0f} s, ran in {m['run_seconds']:.0f} s"
          f" ({m['env_steps_per_second']:,.0f} env steps/s) -> {out_dir.name}/")
    return res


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


# %%
if FAST:
    res = run_sweep("cartpole_ddpg_cpu", OUT, seeds=2,
                    lams=[0, 4, 16], episodes=150, chunk_episodes=25)
else:
    res = run_sweep("cartpole_ddpg", OUT)
res.results.head()

# %% [markdown]
# ## The improvement figure (paper Fig. 3a)
#
# Reward improvement over the prior per training episode: the mixed policy's return
# minus the prior's return from the same initial state, so 0 (black dashed) is
# "as good as the prior". Lines are means over seeds, bands ±1 std across seeds.
# λ = 0 is plain DDPG: the pole falls, it starts tens of thousands below the prior
# and, in the paper, stays far behind every regularised variant; large λ stays
# close to 0 with a narrow band; intermediate λ and adaptive λ end above the prior.
# In fast mode (150 episodes, 2 seeds) λ = 0 squashes the other curves onto the
# zero line, so the second plot repeats the means without it: expect λ = 4 a few
# tens above the prior by the end, λ = 16 at about 0 and adaptive λ slightly below,
# still rising. benchmarks/reports/cartpole_ddpg.md has the 400-episode CPU study
# (λ = 2 and 4 best, every λ ≥ 2 and adaptive above the prior).

# %%
display(Image(filename=str(res.out_dir / "improvement.png")))
cols = results.read_csv(res.out_dir)  # the same rows as res.results, as NumPy columns
plot_means(cols)
# summary.csv: per variant, the final improvement's mean and IQM with 95 % intervals
res.summary[["variant", "n_seeds", "final_mean", "final_mean_low", "final_mean_high",
             "poi_vs_prior"]]

# %% [markdown]
# The same sweep from a shell, with outputs (results.csv, probes.npz, figures) in
# `--out`:
#
#     corerl-sweep cartpole_ddpg_cpu --seeds 2 \
#         --lams 0,4,16 --episodes 150 --out runs/quick
#
# Next: `02_lambda_tradeoff.ipynb` (bias–variance across λ, DDPG vs PPO vs TRPO),
# `03_stability.ipynb` (Theorems 1 and 2), `04_car_following.ipynb` (real and
# generated traffic data).
