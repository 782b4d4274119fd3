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
# # 06 · Your own system: an env and a prior from your code
#
# CORE-RL on a system nobody here wrote, without touching the package: an env
# written in this notebook, registered with `envs_jax.register`, a prior
# **synthesized from its simulator** (`prior.kind: lqr_from_sim`: a crude model with
# wrong masses and lengths, `jax.jacfwd` of the env's step at the upright
# equilibrium, the project's LQR synthesis, a check on the *true* simulator), and a
# sweep over λ by config alone. docs/extending.md is the full guide (a module of your
# own named by import path, `module:Class` / `module:factory`, works the same way).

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
# then the imports. Outputs go to runs/notebooks/06_your_own_system/ in the working directory
# (or to $CORERL_NOTEBOOK_OUT/06_your_own_system/ when that is set, as the tests do).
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
from corerl_jax.variants import Variant

OUT = Path(os.environ.get("CORERL_NOTEBOOK_OUT") or "runs/notebooks") / "06_your_own_system"
OUT.mkdir(parents=True, exist_ok=True)
# %matplotlib inline
print(jax.devices())

# %% [markdown]
# ## The env: a torque-driven inverted pendulum
#
# `θ'' = (g/l) sin θ − b θ' + u/(m l²)`, explicit Euler with 0.05 s steps, torque
# clipped to ±5 N·m, reward −(θ² + 0.1 θ'²) per step, terminal when |θ| > 1 rad,
# 40-step episodes from θ ~ U(−0.3, 0.3). A `PureEnv` reads its physics from
# `self.params` (a pytree), so a crude model is the same class with other params.

# %%
import jax.numpy as jnp
from flax import struct

import envs_jax
from envs_jax.base import PureEnv


@struct.dataclass
class Params:
    mass: float = 1.0     # kg   } what the crude model gets wrong (fields named
    length: float = 1.0   # m    }  *mass* / *length* are scaled by model_error)
    gravity: float = 9.8
    damping: float = 0.1
    max_torque: float = 5.0
    dt: float = 0.05


class TorquePendulum(PureEnv):
    name, obs_size, act_size, episode_steps = "nb_pendulum", 2, 1, 40

    def __init__(self, params=None, **overrides):
        super().__init__(params if params is not None else Params(**overrides))

    def sample_initial_state(self, key):
        return jax.random.uniform(key, (2,), minval=jnp.array([-0.3, -0.1]),
                                  maxval=jnp.array([0.3, 0.1]))

    def next_state(self, x, u):
        p = self.params
        torque = jnp.clip(u[0], -p.max_torque, p.max_torque)
        acc = (p.gravity / p.length * jnp.sin(x[0]) - p.damping * x[1]
               + torque / (p.mass * p.length**2))
        return x + p.dt * jnp.stack([x[1], acc])

    def reward(self, x, u, x_next):
        return -(x_next[0] ** 2 + 0.1 * x_next[1] ** 2)

    def terminated(self, x_next):
        return (jnp.abs(x_next[0]) > 1.0).astype(jnp.float32)

    def deviation_metrics(self, x):
        return {"abs_theta": jnp.abs(x[0])}

    action_low = property(lambda self: -jnp.full((1,), self.params.max_torque))
    action_high = property(lambda self: jnp.full((1,), self.params.max_torque))


envs_jax.register("nb_pendulum", TorquePendulum, overwrite=True)
print("prior kinds it accepts:", envs_jax.prior_kinds("nb_pendulum"))

# %% [markdown]
# ## A prior synthesized from the simulator
#
# `priors.from_sim.synthesize` builds the crude model (mass and length 50 % too large),
# finds the equilibrium by a short root-find, linearizes the step with `jax.jacfwd`,
# synthesizes LQR (`Q = I`, `R = 1`) and checks the prior alone on the TRUE pendulum
# from 64 initial states of the task's distribution. The upright pendulum is
# open-loop unstable (spectral radius > 1); the prior makes it stable.

# %%
from corerl_jax.priors import from_sim

env = envs_jax.make("nb_pendulum")
design = from_sim.synthesize(env, "lqr", model_error=0.5)
print("equilibrium x* =", np.round(design.x_eq, 6), " u* =", design.u_eq)
print("crude A =", np.round(design.A, 4).tolist(), " B =", np.round(design.B, 4).tolist())
print("K =", np.round(design.K, 3), " open-loop radius", round(design.open_loop_radius, 4))
print(design.report.summary())

x0s = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(2), 8))
fig, ax = plt.subplots(figsize=(7, 3.4))
for x0 in x0s:
    es, thetas = env.reset_to(x0), []
    for _ in range(env.episode_steps):
        es = env.step(es, design.prior(es.obs))
        thetas.append(float(es.obs[0]))
    ax.plot(env.params.dt * np.arange(1, env.episode_steps + 1), thetas)
ax.set_xlabel("time (s)"); ax.set_ylabel("θ (rad)"); ax.grid(alpha=0.3)
ax.set_title("the synthesized LQR prior alone on the true pendulum")
plt.show()


# %% [markdown]
# ## A sweep by config alone
#
# The config names the registered env and `prior.kind: lqr_from_sim`; the sweep
# builds and checks the prior itself (a prior that does not stabilize the true system
# is a config error, before anything compiles). Fast mode: 2 seeds × λ ∈ {0, 2, 8} +
# adaptive, 60 episodes, 32-32 networks; `FAST = False`: 6 seeds × the paper's λ
# values + adaptive, 300 episodes, 64-64 networks.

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
cfg = config.from_dict({
    "algo": "ddpg",
    "env": {"name": "nb_pendulum"},
    "prior": {"kind": "lqr_from_sim", "options": {"model_error": 0.5}},
    "sweep": {"seeds": 2 if FAST else 6, "lams": [0, 2, 8] if FAST else [0, 1, 2, 4, 8, 16],
              "adaptive": True, "episodes": 60 if FAST else 300,
              "chunk_episodes": 20, "eval_every": 10},
    "mixing": {"warmup_episodes": 10},
    "ddpg": {"hidden": [32, 32] if FAST else [64, 64], "buffer_size": 20000,
             "batch_size": 64, "noise_sigma": 0.15},
})
cols = run_sweep(cfg, OUT / "sweep")
display(Image(filename=str(OUT / "sweep" / "improvement.png")))
last = cols["episode"] >= cols["episode"].max() - 9
for info in results.variant_order(cols):
    m = last & (cols["variant"] == info["variant"])
    imp = cols["improvement"][m]
    print(f"{info['variant']:>9}: improvement over the prior, last 10 episodes"
          f" {np.nanmean(imp):+.3f} ± {np.nanstd(imp):.3f}")

# %% [markdown]
# ## brax tasks, and your own module
#
# brax's `inverted_pendulum` and `inverted_double_pendulum` are registered through
# `envs_jax/brax_adapter.py` (brax's reward and termination kept; the time limit a
# truncation): `configs/inverted_pendulum_ddpg_cpu.yaml` runs the paper's study on
# them with `lqr_from_sim` priors (benchmarks/reports/brax_tasks.md). Compiling a brax
# step takes a minute or two on a small CPU, so the cell below runs only with
# `FAST = False`.
#
# An env and a prior factory in a module of your own need no `register` call at all:
# `env.name: mypkg.mymodule:MyEnv`, `prior.kind: mypkg.mymodule:make_prior`.

# %%
if not FAST:
    brax_env = envs_jax.make("inverted_pendulum", episode_steps=200)
    d = from_sim.synthesize(brax_env, "lqr", model_error=0.3)
    print("brax inverted_pendulum: open-loop radius", round(d.open_loop_radius, 3))
    print(d.report.summary())

# %% [markdown]
# ## The certificate of your own system
#
# `python -m corerl_jax.stability --config CONFIG --method robust` (here in Python, with the
# pendulum's `cfg` above) reads the prior as a linear law about its equilibrium and builds
# the plant family from the true pendulum to the prior's crude model (mass and length
# × 1.5). It linearizes each cell with `jax.jacfwd`, bounds the nonlinear remainder by
# sampling (the method's assumption, docs/stability.md), and certifies a set per cell of
# plants that holds for every learner within the action bounds. An adversarial learner
# then tries to leave the set, and to reach as far as it can from the upright state.

# %%
from corerl_jax.stability import from_config

res = from_config.run_system(cfg, [2.0, 4.0, 16.0])
from_config.print_table(res)
for p in res["per_lam"]:
    if p["certified"]:
        print(f"lam = {p['lam']:g}: bound / reach = {np.round(p['bound_over_reach'], 2)},"
              f" adversary's largest gauge {p['adversary']['gauge_max']:.6f}"
              " (> 1 would break it)")

# %%
from corerl_jax.stability.cells import certify_system

_, prior, system = from_config.load_system(cfg)
fig, ax = plt.subplots(figsize=(6, 4))
for lam, color in ((4.0, "C0"), (16.0, "C1")):
    cert = certify_system(system, lam)
    for j, cs in enumerate(cert.cells):
        ax.plot(*cs.polygon((0, 1)), color=color, lw=0.8,
                label=f"λ = {lam:g}" if j == 0 else None)
ax.set_xlabel("θ (rad)"); ax.set_ylabel("θ' (rad/s)"); ax.grid(alpha=0.3); ax.legend()
ax.set_title("certified invariant sets, one per cell of plants (true .. crude model)")
plt.show()
