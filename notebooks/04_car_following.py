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
# # 04 · Car following: real and generated traffic, collisions and headways
#
# The paper's second experiment (section 6.2, appendix E): five cars in one lane;
# cars 1–3 and 5 replay recorded human driving, the learner drives car 4 and should
# save fuel without coming close to car 3 (in front) or car 5 (behind). The prior is
# a bang-bang controller that balances the two gaps: safe but wasteful. The paper's
# data are not public; this project has a human-platoon **generator** and a loader
# for the real **OpenACC** recordings (JRC, ZalaZone track). See
# docs/car_following.md.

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
# then the imports. Outputs go to runs/notebooks/04_car_following/ in the working directory
# (or to $CORERL_NOTEBOOK_OUT/04_car_following/ when that is set, as the tests do).
from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])

import dataclasses
import time

import jax
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, Markdown, display

import corerl_jax
from corerl_jax import config
from corerl_jax.outputs import results, stats
from corerl_jax.variants import Variant

OUT = Path(os.environ.get("CORERL_NOTEBOOK_OUT") or "runs/notebooks") / "04_car_following"
OUT.mkdir(parents=True, exist_ok=True)
# %matplotlib inline
print(jax.devices())

# %% [markdown]
# ## The data: generated and real
#
# The real data are read from the folder `CORERL_JAX_OPENACC_DIR` names, when it is set
# (where to get the OpenACC files: docs/car_following.md). Otherwise a small synthetic file in the same
# OpenACC CSV layout is written by `car_data.write_openacc_fixture` (vehicles placed
# on a road by the generator, E/N and gaps written from those positions, with a time
# gap, an empty cell and a negative spacing built in), so the notebook runs anywhere;
# its "real" statistics are then those of the generator. Each source becomes episodes
# `[N, 100, 15]`: 10 s at 10 Hz, x, v, a of the 5 cars. In the OpenACC files `IVS_i`
# is the gap between vehicle i and vehicle i + 1 behind it; every kept window passes
# a physics check (below).

# %%
from envs_jax import car_data

REAL_DIR = Path(os.environ.get(car_data.OPENACC_ENV) or "no OpenACC folder set")
if REAL_DIR.is_dir():
    real_source, REAL_LABEL = f"openacc:{REAL_DIR}", "OpenACC (ZalaZone)"
else:
    fixture = car_data.write_openacc_fixture(OUT / "openacc_fixture.csv")
    real_source, REAL_LABEL = f"openacc:{fixture}", "synthetic OpenACC fixture"
t0 = time.perf_counter()
gen, gen_report = car_data.load_episodes("generated")
real, real_report = car_data.load_episodes(real_source)
print(f"loaded in {time.perf_counter() - t0:.0f} s")
print("generated:", gen.shape, "|", gen_report.summary())
print(f"{REAL_LABEL}:", real.shape, "|", real_report.summary().split(": ", 1)[-1])

# %% [markdown]
# **The physics check.** A gap changes at the speed difference of its own two cars:
# d(gap)/dt = v_front − v_back. Every source must obey it; the loader drops each
# window that does not (rms of the residual above 0.4 m/s) and counts it
# (`kinematics` below). A gap paired with the wrong cars would fail it: that is how
# the first reading of the OpenACC columns (gap to the car in FRONT) was found wrong.

# %%
fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
for ax, (label, eps, rep) in zip(axes, (("generated", gen, gen_report),
                                        (REAL_LABEL, real, real_report))):
    rate, dv = car_data.checks.gap_rates(eps)
    pick = np.random.default_rng(0).choice(rate.size, min(rate.size, 20000), False)
    ax.plot(dv.ravel()[pick], rate.ravel()[pick], ".", ms=1, alpha=0.3)
    lim = np.percentile(np.abs(dv), 99.5)
    ax.plot([-lim, lim], [-lim, lim], "k--", lw=0.8)
    k = rep.kinematics
    ax.set_title(f"{label}: corr {k['corr']:.3f}, rms {k['rms']:.2f} m/s")
    ax.set_xlabel("v_front − v_back (m/s)"); ax.grid(alpha=0.3)
axes[0].set_ylabel("d gap / dt (m/s)")
plt.show()
print("dropped (real):", real_report.dropped)

# %% [markdown]
# **Statistics.** Speeds, accelerations and headways (bumper-to-bumper gaps to the car
# in front) over all samples of all cars. The generator was built to look like human
# platoon driving (optimal velocity model with reaction delay behind a stochastic
# leader); the ZalaZone runs are a few test-track sessions, so they cover a narrower
# range of speeds.

# %%
SPEED = list(car_data.SPEED_COLUMNS)
ACCEL = list(car_data.ACCEL_COLUMNS)
POS = list(car_data.POSITION_COLUMNS)

def quantities(eps):
    x = eps[:, :, POS]
    return {"speed (m/s)": eps[:, :, SPEED].ravel(),
            "acceleration (m/s²)": eps[:, :, ACCEL].ravel(),
            "headway (m)": (x[:, :, :-1] - x[:, :, 1:]).ravel()}

data = {"generated": quantities(gen), REAL_LABEL: quantities(real)}
rows = ["| quantity | data | mean | std | 1 % | 50 % | 99 % |",
        "|---|---|---:|---:|---:|---:|---:|"]
for q in data["generated"]:
    for label, d in data.items():
        p1, p50, p99 = np.percentile(d[q], [1, 50, 99])
        rows.append(f"| {q} | {label} | {d[q].mean():.2f} | {d[q].std():.2f} |"
                    f" {p1:.2f} | {p50:.2f} | {p99:.2f} |")
display(Markdown("\n".join(rows)))

fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
for ax, q in zip(axes, data["generated"]):
    lo, hi = np.percentile(np.concatenate([d[q] for d in data.values()]), [0.2, 99.8])
    for label, d in data.items():
        ax.hist(d[q], bins=60, range=(lo, hi), density=True, alpha=0.5, label=label)
    ax.set_xlabel(q); ax.grid(alpha=0.3)
axes[0].set_ylabel("density"); axes[0].legend(fontsize=8)
plt.show()

fig, axes = plt.subplots(1, 2, figsize=(12, 3.4), sharey=True)
for ax, (label, eps) in zip(axes, (("generated", gen), (REAL_LABEL, real))):
    ep = eps[len(eps) // 3]
    t = car_data.SAMPLE_DT * np.arange(car_data.EPISODE_ROWS)
    for car in range(1, car_data.N_CARS + 1):
        ax.plot(t, ep[:, car_data.column(car, "v")], label=f"car {car}")
    ax.set_title(f"one episode, {label}"); ax.set_xlabel("time (s)"); ax.grid(alpha=0.3)
axes[0].set_ylabel("speed (m/s)"); axes[0].legend(fontsize=8, ncol=5)
plt.show()

# %% [markdown]
# ## The priors
#
# Both act on g = Kp·Δs + Kd·Δv, with Δs the difference of car 4's two gaps and Δv
# that of the relative speeds: g > 0 means car 4 is nearer car 5 than car 3.
# `bang_bang` (the paper's) accelerates at +2.5 m/s² when g > 0 and brakes at
# −5 m/s² when g < 0; `pd` is a saturated linear law on the same signal. Below, each
# prior alone on episodes drawn from each data set (`priors.car_following.evaluate_prior`,
# with the paper's random push when a gap is ≤ 6 m). The bang-bang prior keeps the
# gaps balanced but burns fuel jumping between its two levels: that is the waste the
# paper's learner removes. (docs/car_following.md has the 1000-episode table.)

# %%
from corerl_jax.priors import car_following as car_priors
from envs_jax import car_following

envs = {label: car_following.CarFollowingEnv(params=car_following.make_params(eps))
        for label, eps in (("generated", gen), (REAL_LABEL, real))}
keys = jax.random.split(jax.random.PRNGKey(0), 200 if FAST else 1000)
rows = ["| prior | data | return | collisions / episode | episodes with a collision |"
        " fuel | min front / back headway (m) |", "|---|---|---:|---:|---:|---:|---:|"]
for kind in ("bang_bang", "pd"):
    prior = car_priors.make_car_prior(kind)
    for label, env in envs.items():
        m = car_priors.evaluate_prior(env, prior, keys)
        m = {k: np.asarray(v) for k, v in m.items()}
        rows.append(
            f"| {kind} | {label} | {m['return'].mean():.0f} ± {m['return'].std():.0f} |"
            f" {m['collisions'].mean():.3f} | {100 * np.mean(m['collisions'] > 0):.1f} % |"
            f" {m['fuel'].mean():.0f} | {m['min_front_headway'].mean():.1f} /"
            f" {m['min_back_headway'].mean():.1f} |")
display(Markdown("\n".join(rows)))


# %% [markdown]
# ## A short DDPG sweep
#
# Fast mode: `configs/car_following_ddpg_cpu.yaml` (generated data, bang-bang
# prior, 50-40 networks) shrunk to 2 seeds × λ ∈ {0, 5} + adaptive λ, 100 episodes.
# `FAST = False`: the paper's `configs/car_following_ddpg.yaml` (6 seeds ×
# λ ∈ {0, 1, 2, 5, 10, 15} + adaptive, 2600 episodes). To train on the real
# recordings instead, set `SWEEP_DATA = real_source`.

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


# %%
SWEEP_DATA = "generated"  # or real_source: the OpenACC recordings
if FAST:
    cfg = config.load("car_following_ddpg_cpu")
    cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(
        cfg.sweep, seeds=2, lams=(0.0, 5.0), episodes=100, chunk_episodes=25))
else:
    cfg = config.load("car_following_ddpg")
cfg = dataclasses.replace(cfg, env=dataclasses.replace(
    cfg.env, params={**cfg.env.params, "data": SWEEP_DATA}))
cols = run_sweep(cfg, OUT / "sweep")
display(Image(filename=str(OUT / "sweep" / "improvement.png")))
plot_means(cols)
display(Markdown(stats.summary_markdown(stats.summarize(cols))))

# %% [markdown]
# **What to look for.** The paper (section 6.2): the regularised learners save fuel
# relative to the bang-bang prior without collisions, plain DDPG (λ = 0) does far
# worse, and λ ≈ 5 or adaptive λ is best. In fast mode (100 episodes) λ = 0 stays
# thousands below the prior, while λ = 5 is above it from the first episodes: mixing
# the bang-bang with an untrained actor's small actions already scales the prior's
# jumps by λ/(1+λ) = 5/6 and saves fuel, and DDPG adds to that within a few dozen
# episodes. Adaptive λ dips right after its warm-up (episode 51, when λ leaves 6 for
# the TD-error rule) and recovers. benchmarks/reports/car_following.md has the
# 400-episode CPU study on both data sources.
#
# ## Collisions and headways
#
# Per-episode statistics of the mixed policy, with the prior alone on the same
# episode (same recorded traffic, same pushes) as the `prior_` columns:
# `collisions` counts steps × headways below 2 m, `min_front_headway` and
# `min_back_headway` are the smallest gaps in the episode, `fuel` the reward's fuel
# term.

# %%
variants = [r["variant"] for r in stats.summarize(cols)]
rows = ["| variant | collisions / episode (prior) | episodes with a collision |"
        " fuel (prior) | mean min front / back headway (m) (prior) |",
        "|---|---:|---:|---:|---:|"]
for v in variants:
    m = cols["variant"] == v
    mean = {k: cols[k][m].mean() for k in cols if "collisions" in k or "fuel" in k
            or "headway" in k}
    rows.append(
        f"| {v} | {mean['collisions']:.2f} ({mean['prior_collisions']:.2f}) |"
        f" {100 * np.mean(cols['collisions'][m] > 0):.1f} % |"
        f" {mean['fuel']:.0f} ({mean['prior_fuel']:.0f}) |"
        f" {mean['min_front_headway']:.1f} / {mean['min_back_headway']:.1f}"
        f" ({mean['prior_min_front_headway']:.1f} /"
        f" {mean['prior_min_back_headway']:.1f}) |")
display(Markdown("\n".join(rows)))

fig, axes = plt.subplots(1, 3, figsize=(15, 4), layout="constrained")
window = max(1, len(np.unique(cols["episode"])) // 10)
for v in variants:
    m = cols["variant"] == v
    eps, coll = seed_episode(cols, m, "collisions")
    per_ep = np.nanmean(coll, axis=0)
    smooth = np.convolve(per_ep, np.ones(window) / window, mode="valid")
    axes[0].plot(eps[window - 1:], smooth, label=v)
axes[0].set_xlabel("episode")
axes[0].set_ylabel(f"collisions / episode ({window}-episode mean)")
axes[0].set_title("collisions during training"); axes[0].legend(fontsize=8)
for ax, side in zip(axes[1:], ("front", "back")):
    data = [cols[f"min_{side}_headway"][cols["variant"] == v] for v in variants]
    data.append(cols[f"prior_min_{side}_headway"][cols["variant"] == variants[0]])
    ax.boxplot(data, showfliers=False)
    ax.set_xticks(np.arange(1, len(data) + 1), [*variants, "prior"])
    ax.axhline(2.0, color="tab:red", ls="--", lw=1, label="collision (2 m)")
    ax.axhline(10.0, color="tab:orange", ls=":", lw=1, label="near penalty (10 m)")
    ax.set_ylabel(f"min {side} headway per episode (m)")
    ax.set_title(f"smallest gap to the car {'in front' if side == 'front' else 'behind'}")
axes[2].legend(fontsize=8, loc="lower right")
for ax in axes:
    ax.grid(alpha=0.3)
plt.show()

# %% [markdown]
# The prior keeps both gaps well away from the 2 m collision line. Plain DDPG
# (λ = 0) collides in every episode; its *negative* back gaps mean that the recorded
# car 5, which replays its recording and does not react (`follower: replay`, as in
# the paper), has driven through car 4 after car 4 braked. The regularised variants
# inherit the prior's gap keeping, with a few collisions while they learn (adaptive
# λ mostly just after its warm-up): the safety half of the paper's argument. The
# `follower: reactive` env option makes car 5 a driver model that reacts to car 4
# (docs/car_following.md).
