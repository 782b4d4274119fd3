"""Write the tutorial notebooks of ``notebooks/`` (outputs cleared) from this one script.

    python notebooks/build_notebooks.py          # rewrites notebooks/0*.ipynb

Every notebook starts with the same cells: what it shows, an install cell that works in
Colab (``pip install -e`` of a cloned checkout) and does nothing locally, ``FAST = True``
(a few minutes on a 2-core CPU; ``False``: the paper's settings, for a GPU runtime), and
one XLA device per CPU core. Edit the cells here, not in the ``.ipynb`` files, and run
this script again; ``tests/test_notebooks.py`` executes them in fast mode.
"""

from __future__ import annotations

import sys
import textwrap
from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_markdown_cell, new_notebook

HERE = Path(__file__).resolve().parent


def md(text: str):
    return new_markdown_cell(textwrap.dedent(text).strip())


def code(text: str):
    return new_code_cell(textwrap.dedent(text).strip())


# --------------------------------------------------------------------------- shared cells
SETUP_NOTE = """
## Set-up

**In Colab** (or any fresh runtime): the package is installed from a checkout of this
repository. Put one in the runtime's working directory first, e.g. in a new cell

    !git clone <URL of your copy of the corerl-jax repository> corerl-jax

(or upload a zip of the repository and `!unzip` it), then run the cell below. It finds
the checkout (the working directory, a folder above it, or a folder just below it) and
runs `pip install -e` on it; on a GPU runtime it installs the CUDA build of jax
(`pip install -e ".[cuda]"`). For a GPU pick *Runtime → Change runtime type* first.

**Locally**, after the README's `pip install -e ".[dev]"`, the cell does nothing except
find the repository (the configs are read from its `configs/` folder).
"""

INSTALL = '''
# Install corerl-jax from a checkout when it is not importable (Colab); locally a no-op.
import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path


def find_repo_root():
    """The corerl-jax checkout: the working directory, a folder above it, or one below."""
    here = Path.cwd().resolve()
    below = sorted(p for p in here.iterdir() if p.is_dir() and not p.name.startswith("."))
    for d in [here, *here.parents, *below]:
        if (d / "pyproject.toml").is_file() and (d / "corerl_jax").is_dir():
            return d
    return None


ROOT = find_repo_root()
IN_COLAB = "google.colab" in sys.modules
if importlib.util.find_spec("corerl_jax") is None:
    if ROOT is None:
        raise RuntimeError("corerl_jax is not installed and no checkout of the repository"
                           " was found here: clone it first (see the note above)")
    extra = "[cuda]" if shutil.which("nvidia-smi") else ""
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "-e", f"{ROOT}{extra}"],
                   check=True)
    sys.path.insert(0, str(ROOT))  # this kernel started before the install
if ROOT is None:
    raise RuntimeError("the notebooks read configs/ from a checkout of the repository;"
                       " none was found above or below the working directory")
print(f"repository: {ROOT.name}/ (Colab: {IN_COLAB})")
'''

FAST = """
FAST = True  # True: tiny grids, a few minutes on a 2-core CPU. False: paper scale (GPU).
"""

FAST_NOTE = """
`FAST = True` shrinks every run (fewer seeds, λ values and episodes, as each cell says)
so that the whole notebook runs top to bottom on a 2-core CPU in a few minutes; the
curves are then short and noisy, and the markdown says what to expect at paper scale.
`FAST = False` uses the paper-settings configs of `configs/` unchanged: hours on a CPU,
minutes to an hour on one GPU.
"""


def devices(name: str) -> str:
    return f'''
# One XLA device per CPU core (must run before jax is imported; no effect on a GPU),
# then the imports. Outputs go to runs/notebooks/{name}/ in the repository
# (or to $CORERL_NOTEBOOK_OUT/{name}/ when that is set, as the tests do).
from corerl_jax.hostdevices import configure_host_devices

configure_host_devices([])

import dataclasses
import time

import jax
import matplotlib.pyplot as plt
import numpy as np
from IPython.display import Image, Markdown, display

from corerl_jax import config, results, sweep

OUT = Path(os.environ.get("CORERL_NOTEBOOK_OUT") or ROOT / "runs" / "notebooks") / "{name}"
OUT.mkdir(parents=True, exist_ok=True)
%matplotlib inline
print(jax.devices())
'''


def header(title: str, intro: str, name: str) -> list:
    return [md(f"# {title}\n\n" + textwrap.dedent(intro).strip()), md(SETUP_NOTE), code(INSTALL),
            code(FAST), md(FAST_NOTE), code(devices(name))]


RUN_SWEEP = '''
def run_sweep(cfg, out_dir):
    """Run a sweep (one compiled program), write results.csv and the figures to out_dir."""
    cfg = config.validate(cfg)
    t0 = time.perf_counter()
    out = sweep.run(cfg, progress=True)
    sweep.write_outputs(out, out_dir)
    print(f"compiled in {out.compile_seconds:.0f} s, ran in {out.run_seconds:.0f} s"
          f" ({out.env_steps / out.run_seconds:,.0f} env steps/s); total"
          f" {time.perf_counter() - t0:.0f} s -> {out_dir.name}/")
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
    from corerl_jax import plot

    cols = results.exclude_diverged(cols)
    window = plot.auto_smooth_window(len(np.unique(cols["episode"])))
    fig, ax = plt.subplots(figsize=(7.5, 3.6))
    for info in results.variant_order(cols):
        if info["variant"] not in skip:
            eps, m = seed_episode(cols, cols["variant"] == info["variant"], "improvement")
            ax.plot(eps, np.nanmean(plot.moving_average(m, window), axis=0),
                    ls="--" if info["lam_mode"] == "adaptive" else "-",
                    label=plot.variant_label(info))
    ax.axhline(0, color="k", ls=(0, (4, 3)), lw=1, label="prior")
    ax.set_xlabel("episode"); ax.set_ylabel("improvement over prior"); ax.grid(alpha=0.3)
    ax.set_title(title, fontsize=10); ax.legend(fontsize=8, loc="lower right")
    plt.show()
'''


# --------------------------------------------------------------------------- 01 quickstart
def quickstart():
    name = "01_quickstart"
    cells = header("01 · Quickstart: CORE-RL on the cartpole", """
        CORE-RL (Cheng, Verma, Orosz, Chaudhuri, Yue, Burdick, *Control Regularization for
        Reduced Variance Reinforcement Learning*, ICML 2019) mixes the action of a
        reinforcement learner with that of a **control prior** designed from a crude model
        of the system:

        $$u = \\frac{1}{1+\\lambda}\\,u_{rl} + \\frac{\\lambda}{1+\\lambda}\\,u_{prior}(s).$$

        The larger λ, the closer the executed policy stays to the prior: less variance
        across training runs (Theorem 1), stability guarantees (Theorem 2), but a bias
        towards the prior's (sub-optimal) behaviour. In this notebook: the cartpole, its
        H∞ prior, one short sweep over λ, and the figure the paper's Fig. 3a shows.
        """, name)
    cells += [
        md("""
        ## The cartpole

        The paper's continuous cartpole (`envs_jax/cartpole.py`): state
        s = [x, ẋ, θ, θ̇] (m, m/s, rad, rad/s), action the force on the cart in N, clipped
        to ±10 N, Euler steps of τ = 0.02 s, 100 steps (2 s) per episode, reward
        −100|θ| − 2x² per step, initial θ ~ U(−0.5, 0.5) rad. The pole starts upright-ish
        and the task is to keep it up and the cart near 0: every return is ≤ 0.
        """),
        code("""
        import envs_jax
        from envs_jax import cartpole

        env = envs_jax.make("cartpole")
        state = env.reset(jax.random.PRNGKey(0))
        print("observation", state.obs, "| action bounds", env.action_low, env.action_high)
        state = env.step(state, jax.numpy.array([1.0]))  # push the cart with 1 N for 20 ms
        print("after one step", state.obs, "reward", float(state.reward))
        """),
        md("""
        ## The control prior

        The prior is an H∞ state-feedback law `u = clip(K s, ±10 N)` synthesised from a
        **crude** linear model whose masses and pole length are 60 % too large
        (`corerl_jax/priors/cartpole.py`, docs/priors.md). Below: the prior alone on the *true*
        cartpole from a few initial angles. It brings the pole back upright, slowly
        (the cart drifts for a while); that sluggishness is what the learner can improve.
        """),
        code("""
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
        """),
        md("""
        ## One sweep: seeds × λ as one compiled program

        `sweep.run(cfg)` trains every (λ, seed) pair of the config at once: the grid is
        flattened, `vmap`ped, `jit`ted and sharded over the devices. Run *i* of every λ
        shares its random keys (same initial networks, states and noise), so the
        comparison between λ values is paired. The config is loaded from YAML and
        shrunk with `dataclasses.replace` (the YAML files stay as they are).

        In fast mode: DDPG with 64-64 networks, 2 seeds × λ ∈ {0, 4, 16} + adaptive λ,
        150 episodes (the CPU config `configs/cartpole_ddpg_cpu.yaml` has 6 seeds,
        6 λ values and 400 episodes). `FAST = False` runs `configs/cartpole_ddpg.yaml`,
        the paper's study: 400-300 networks, 6 seeds × λ ∈ {0, 1, 2, 4, 8, 16} +
        adaptive, 1500 episodes.
        """),
        code(RUN_SWEEP),
        code("""
        if FAST:
            cfg = config.load(ROOT / "configs" / "cartpole_ddpg_cpu.yaml")
            cfg = dataclasses.replace(
                cfg, sweep=dataclasses.replace(cfg.sweep, seeds=2, lams=(0.0, 4.0, 16.0),
                                               episodes=150, chunk_episodes=25))
        else:
            cfg = config.load(ROOT / "configs" / "cartpole_ddpg.yaml")
        cols = run_sweep(cfg, OUT)
        """),
        md("""
        ## The improvement figure (paper Fig. 3a)

        Reward improvement over the prior per training episode: the mixed policy's return
        minus the prior's return from the same initial state, so 0 (black dashed) is
        "as good as the prior". Lines are means over seeds, bands ±1 std across seeds.
        λ = 0 is plain DDPG: the pole falls, it starts tens of thousands below the prior
        and, in the paper, stays far behind every regularised variant; large λ stays
        close to 0 with a narrow band; intermediate λ and adaptive λ end above the prior.
        In fast mode (150 episodes, 2 seeds) λ = 0 squashes the other curves onto the
        zero line, so the second plot repeats the means without it: expect λ = 4 a few
        tens above the prior by the end, λ = 16 at about 0 and adaptive λ slightly below,
        still rising. benchmarks/reports/cartpole_ddpg.md has the 400-episode CPU study
        (λ = 2 and 4 best, every λ ≥ 2 and adaptive above the prior).
        """),
        code("""
        display(Image(filename=str(OUT / "improvement.png")))
        plot_means(cols)
        display(Markdown(results.summary_markdown(results.summarize(cols))))
        """),
        md("""
        The same sweep from a shell, with outputs (results.csv, probes.npz, figures) in
        `--out`:

            python -m corerl_jax.sweep configs/cartpole_ddpg_cpu.yaml --seeds 2 \\
                --lams 0,4,16 --episodes 150 --out runs/quick

        Next: `02_lambda_tradeoff.ipynb` (bias–variance across λ, DDPG vs PPO vs TRPO),
        `03_stability.ipynb` (Theorems 1 and 2), `04_car_following.ipynb` (real and
        generated traffic data).
        """),
    ]
    return name, cells


# --------------------------------------------------------------------------- 02 trade-off
def tradeoff():
    name = "02_lambda_tradeoff"
    cells = header("02 · The λ trade-off: bias against variance", """
        The paper's central claim (section 4, Fig. 3b): regularising with a prior
        **reduces the variance** of learning (Theorem 1: the policy's variance scales by
        (1/(1+λ))²) at the price of a **bias** towards the prior. So performance is best
        at an intermediate λ, and the adaptive rule λ_t = λ_max (1 − exp(−C |δ_{t−1}|)),
        which leans on the prior when the critic's TD error δ is large, should be among the
        best. This notebook measures the trade-off with DDPG, looks at what the adaptive
        rule does, and repeats the study with PPO and TRPO.
        """, name)
    cells += [
        code(RUN_SWEEP),
        md("""
        ## DDPG across λ

        Fast mode: 3 seeds × λ ∈ {0, 2, 8} + adaptive, 150 episodes, the CPU config's
        64-64 networks. `FAST = False`: the paper's `configs/cartpole_ddpg.yaml`.
        """),
        code("""
        if FAST:
            ddpg_cfg = config.load(ROOT / "configs" / "cartpole_ddpg_cpu.yaml")
            ddpg_cfg = dataclasses.replace(
                ddpg_cfg, sweep=dataclasses.replace(ddpg_cfg.sweep, seeds=3, lams=(0.0, 2.0, 8.0),
                                                    episodes=150, chunk_episodes=25))
        else:
            ddpg_cfg = config.load(ROOT / "configs" / "cartpole_ddpg.yaml")
        ddpg = run_sweep(ddpg_cfg, OUT / "ddpg")
        """),
        md("""
        **Fig. 3b.** Left: the final improvement over the prior (mean of each seed's last
        10 % of episodes; error bars: std across seeds). Right: the std of the improvement
        over *all* episodes of *all* seeds, the paper's measure of variance. What the
        paper reports: the variance falls monotonically with λ; performance peaks at an
        intermediate λ (≈ 4 on the cartpole); adaptive λ is among the best. The CPU study
        (benchmarks/reports/cartpole_ddpg.md) reproduces the first two (best λ between 2
        and 4) and finds adaptive mid-pack. With fast mode's 150 episodes λ = 0 has not
        learned to hold the pole at all, so expect its variance to be orders of magnitude
        above the others (the right panel switches to a log scale).
        """),
        code("""
        display(Image(filename=str(OUT / "ddpg" / "lambda_tradeoff.png")))
        display(Image(filename=str(OUT / "ddpg" / "improvement.png")))
        plot_means(ddpg)
        display(Markdown(results.summary_markdown(results.summarize(ddpg))))
        """),
        md("""
        ## What the adaptive λ does

        The `lam_mean` column is the mean λ over an episode's steps. During the warm-up
        (`warmup_episodes`, 50 for DDPG) λ is the constant `lam_warmup` = 10; afterwards it
        follows the TD error: near λ_max = 15 when the critic is badly wrong, lower as
        the critic's errors shrink. On the cartpole the per-step rewards are −10 to −50
        and the TD errors stay sizeable: after the warm-up the episode means jump between
        a few and λ_max from one episode to the next and average about 9, so adaptive λ
        behaves much like a fixed λ ≈ 9 (the CPU report discusses this). The paper's
        runs were longer (1500 episodes, 400-300 networks), leaving the critic time to
        become accurate.
        """),
        code("""
        eps, lam_seeds = seed_episode(ddpg, ddpg["lam_mode"] == "adaptive", "lam_mean")
        fig, ax = plt.subplots(figsize=(7, 3.6))
        ax.plot(eps, lam_seeds.T, color="tab:red", alpha=0.35, lw=1)
        ax.plot(eps, lam_seeds.mean(0), color="tab:red", lw=2, label="adaptive λ, mean over seeds")
        ax.axhline(ddpg_cfg.mixing.lam_max, color="k", ls="--", lw=1, label="λ_max")
        ax.axvline(ddpg_cfg.mixing.warmup_episodes, color="k", ls=":", lw=1, label="end of warm-up")
        ax.set_xlabel("episode"); ax.set_ylabel("mean λ over the episode"); ax.grid(alpha=0.3)
        ax.set_title("DDPG: the adaptive weight during training"); ax.legend(fontsize=8)
        plt.show()
        """),
        md("""
        ## DDPG vs PPO vs TRPO

        CORE-RL is learner-agnostic: the paper also regularised PPO and TRPO. The same
        sweep machinery runs them (`algo: ppo | trpo`, docs/learners.md). On-policy
        learners need many more episodes than DDPG (one update per batch of `n_envs`
        episodes), so each gets its own budget. Fast mode: 2 seeds, the same λ values,
        600 episodes (60 updates of 10 episodes) from `configs/cartpole_{ppo,trpo}_cpu.yaml`
        (which run 3000). Expect PPO and TRPO to be far from converged: their λ = 0 stays
        thousands below the prior, while the regularised variants stay within tens of the
        prior's return from the first episode on, because the mixed policy inherits the
        prior's behaviour. `FAST = False`: `configs/cartpole_{ppo,trpo}.yaml`, the reference
        scripts' settings (20 000 and 40 000 episodes).
        """),
        code("""
        onpolicy = {}
        for algo in ("ppo", "trpo"):
            if FAST:
                c = config.load(ROOT / "configs" / f"cartpole_{algo}_cpu.yaml")
                c = dataclasses.replace(
                    c, sweep=dataclasses.replace(c.sweep, seeds=2, lams=(0.0, 2.0, 8.0),
                                                 episodes=600, chunk_episodes=200))
            else:
                c = config.load(ROOT / "configs" / f"cartpole_{algo}.yaml")
            onpolicy[algo] = run_sweep(c, OUT / algo)
        """),
        md("""
        Final improvement (symlog scale) and all-episode std per variant for the three
        learners (adaptive at the right). For every learner the variance falls by orders
        of magnitude as λ grows — that part of the argument does not depend on the
        learner — while which λ performs best depends on how far each learner got in its
        budget: in fast mode, DDPG's λ = 2 is the only variant clearly above the prior.
        """),
        code("""
        studies = {"DDPG": ddpg, "PPO": onpolicy["ppo"], "TRPO": onpolicy["trpo"]}
        fig, (ax_p, ax_v) = plt.subplots(1, 2, figsize=(12, 4))
        for k, (label, cols) in enumerate(studies.items()):
            s = results.summarize(cols)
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
            table = results.summary_markdown(results.summarize(cols))
            display(Markdown(f"**{label}**\\n\\n{table}"))
        """),
        md("""
        Each study's own figures are in `runs/notebooks/02_lambda_tradeoff/<learner>/`
        (`improvement.png`, `lambda_tradeoff.png`); e.g. PPO's:
        """),
        code("""
        display(Image(filename=str(OUT / "ppo" / "improvement.png")))
        """),
    ]
    return name, cells


# --------------------------------------------------------------------------- 03 stability
def stability_nb():
    name = "03_stability"
    cells = header("03 · Stability: a certified invariant set, Theorem 2, and Theorem 1", """
        Two theoretical results of the paper, checked against training runs:

        * **Theorem 2** (section 5): with an H∞ prior, the mixed policy keeps the state
          inside a set S_st(λ) that shrinks as λ grows — a stability guarantee *during*
          learning. The paper's Fig. 4 compares that set with the largest deviation
          max |θ| reached while learning. For this project's prior the paper's bound is
          vacuous (thousands of radians), so the notebook starts with a **robust
          certificate** that is not: invariant sets for every plant between the crude
          model and the true cartpole, every learner action within the bounds, with the
          prior's saturation, attacked by an adversary on the nonlinear simulator.
        * **Theorem 1** (section 4): across training runs, the variance of the mixed
          policy is (1/(1+λ))² times the variance of the RL policy.

        `corerl_jax/stability/` computes both sets (docs/stability.md has the derivations,
        every assumption and what is and is not proven); `corerl_jax/variance.py`
        measures the variance of the mixed action across seeds at fixed probe states.
        """, name)
    cells += [
        code(RUN_SWEEP),
        md("""
        ## A sweep over fixed λ

        Both checks compare fixed λ values, and Theorem 1's ratio needs λ = 0. Fast mode:
        DDPG, 3 seeds × λ ∈ {0, 1, 4, 16}, no adaptive variant, 150 episodes.
        `FAST = False`: the paper's grid (`configs/cartpole_ddpg.yaml` without adaptive).
        """),
        code("""
        if FAST:
            cfg = config.load(ROOT / "configs" / "cartpole_ddpg_cpu.yaml")
            cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(
                cfg.sweep, seeds=3, lams=(0.0, 1.0, 4.0, 16.0), adaptive=False,
                episodes=150, chunk_episodes=25))
        else:
            cfg = config.load(ROOT / "configs" / "cartpole_ddpg.yaml")
            cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, adaptive=False))
        # run with out_dir: the checkpoints keep the replay buffers (the visited states)
        t0 = time.perf_counter()
        out = sweep.run(config.validate(cfg), progress=True, out_dir=OUT, overwrite=True)
        sweep.write_outputs(out, OUT)
        print(f"ran in {time.perf_counter() - t0:.0f} s -> {OUT.name}/")
        cols = results.read_csv(OUT)
        lams = sorted({float(v) for v in cols["lam"][cols["lam_mode"] == "fixed"]})
        """),
        md("""
        ## A robust certificate

        The plant is unknown: somewhere between the true cartpole and the crude model the
        prior was designed on (masses and pole length ×1 to ×1.6). `cartpole_robust` cuts
        that family into 32 cells and finds, for each cell, a convex set (a zonotope) that
        no learner action sequence within ±10 N can leave, for any plant of the cell, under
        the executed action clip((u_rl + λ clip(Ks))/(1+λ)) and the true sin/cos dynamics.
        Everything but the nominal closed loop of the cell (the learner's share, the
        prior's dead zone, the plant error, the nonlinearity) is a bounded disturbance, and
        the set is the peak-to-peak reach of that loop, sized by a verified fixed point.
        Whatever the real plant, its cell's set is invariant, so from the origin |θ| never
        exceeds the largest cell bound. It also looks for ONE ellipsoid for the whole
        family (a stronger claim that even survives a plant that switches every step); that
        exists only for large λ.

        The adversary then searches learner action sequences by gradient ascent and greedy
        bang-bang rules on the nonlinear simulator, from states on each set's boundary,
        and checks the states it reaches with the set's exact gauge: it must not get out.
        From the origin it measures how tight the bound is, over 1000 steps with one plant
        of the family at a time (the physical worst case: what it reaches lies in the
        plant's cell set). At λ = 0 the learner has full authority, and at λ = 1 it can
        cancel the saturated prior: not certified. About a minute.
        """),
        code("""
        from corerl_jax import stability
        from corerl_jax.stability.cli import run_robust

        robust = run_robust(lams)
        rows = ["| λ | certified | θ bound (rad) | x bound (m) | adversary max gauge |"
                " \\\\|θ\\\\| from the origin, one plant | bound / reach |"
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
        display(Markdown("\\n".join(rows)))
        for c in robust.primaries:
            if not c.certified:
                print(f"λ = {c.lam:g}: not certified: {c.reason}")
        """),
        md("""
        **Fig. 4, redrawn.** The certified sets on (θ, θ̇) and (x, ẋ), with the states of
        the last 50 episodes of each run on top (read from the replay buffers of the
        sweep's last checkpoint); right, the bounds against λ. Learning starts from
        |θ0| ≤ 0.5 rad, outside every certified set: the certificate says nothing about
        those states (it is an invariant set, not a region of attraction), only that once
        inside, no admissible learner gets out.
        """),
        code("""
        replay = stability.replay_rows(OUT, fields=("obs", "next_obs", "u_rl"))
        path = stability.plot_certified_sets(robust, OUT / "stability.png",
                                             {lam: d["obs"] for lam, d in replay.items()},
                                             adversary=robust.adversary)
        display(Image(filename=str(path)))
        for c in robust.primaries:
            if c.certified and c.lam in replay:
                print(f"λ = {c.lam:g}:", stability.certificate_on_data(c, replay[c.lam], 10.0))
        """),
        md("""
        ## Theorem 2 as the paper states it: the stability region

        `cartpole_stability(lams)` builds the H∞ design, estimates the model-error bound
        C_D = sup ‖d(s, a)‖ over the state box of the set C (dense sampling plus gradient
        ascent in JAX), takes C_π = 20 N (the largest possible ‖u_rl − u_prior‖) and
        evaluates the radii and the forward-invariant set {sᵀPs ≤ c(λ)} for each λ
        (about 10–30 s). The radius decreases with λ — the theorem's claim (c) — but
        weakly: as λ → ∞ the C_π term vanishes and the model-error term remains.
        """),
        code("""
        res = stability.cartpole_stability(lams)
        c = res.constants
        print(f"C_D = {c.C_D:.4f}, C_pi = {c.C_pi:g} N, sigma_m = {c.sigma_m:.3f},"
              f" ||P|| = {c.P_norm:,.0f}, rho_P = {c.rho_P:.6f}")
        rows = ["| λ | r(λ) discrete | r_c(λ) paper formula | θ bound (rad) | x bound (m) |",
                "|---|---:|---:|---:|---:|"]
        for i, lam in enumerate(res.lams):
            rows.append(f"| {lam:g} | {res.radius[i]:,.0f} | {res.radius_continuous[i]:,.0f} |"
                        f" {res.theta_bound[i]:,.0f} | {res.x_bound[i]:,.0f} |")
        display(Markdown("\\n".join(rows)))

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
        """),
        md("""
        ## The set against the maximum deviation during learning (paper Fig. 4)

        Every episode records `max_abs_theta` and `max_abs_x`, the largest |θ| and |x| of
        that episode. The table compares their maxima over all training episodes of all
        seeds with the invariant set's coordinate bounds; the figure is Fig. 4 (left: the
        set projected on (θ, x) and each run's maxima, log-log; right: the maxima against
        λ with the bounds). Read it with docs/stability.md's caveat: for this design the
        bounds are thousands of radians, far outside the box where the model-error bound
        holds, so "inside" is trivially true — the guarantee is **vacuous** here. The
        measured maxima still shrink with λ as in the paper: with λ ≥ 4 the pole never
        leans further than its initial angle (|θ0| ≤ 0.5 rad), with small λ it falls over
        in early episodes.
        """),
        code("""
        summary = stability.stability_summary(cols, res)
        rows = ["| λ | max \\\\|θ\\\\| | θ bound | max \\\\|x\\\\| | x bound | inside |"
                " inside the box of C |", "|---|---:|---:|---:|---:|:---:|:---:|"]
        for r in summary:
            rows.append(f"| {r['lam']:g} | {r['max_abs_theta']:.3g} | {r['theta_bound']:,.0f} |"
                        f" {r['max_abs_x']:.3g} | {r['x_bound']:,.0f} | {r['inside']} |"
                        f" {r['inside_box']} |")
        display(Markdown("\\n".join(rows)))
        path = stability.plot_stability(cols, res, OUT / "stability_paper.png")
        display(Image(filename=str(path)))
        """),
        md("""
        The deviation over training, per λ: the largest |θ| of each episode (maximum over
        seeds). The grey line is |θ| = 0.5 rad, the initial-angle range and the θ limit of
        the set C. Plain DDPG lets the pole swing over (|θ| of several rad) in almost
        every episode, λ = 1 in some early ones; for λ = 4 and λ = 16 the curves coincide
        (paired seeds start from the same states): the largest |θ| of the episode is its
        initial angle.
        """),
        code("""
        fig, ax = plt.subplots(figsize=(7, 3.8))
        for lam in lams:
            m = (cols["lam_mode"] == "fixed") & (cols["lam"] == lam)
            eps, th = seed_episode(cols, m, "max_abs_theta")
            ax.plot(eps, np.nanmax(th, axis=0), label=f"λ = {lam:g}", lw=1.2)
        ax.axhline(0.5, color="0.5", ls="--", lw=1)
        ax.set_yscale("log"); ax.set_xlabel("episode"); ax.set_ylabel("max |θ| (rad), worst seed")
        ax.grid(alpha=0.3, which="both"); ax.legend(fontsize=8)
        ax.set_title("Maximum deviation during learning")
        plt.show()
        """),
        md("""
        ## Theorem 1: the variance of the mixed policy across seeds

        After every episode the sweep records the deterministic mixed action at 16 fixed
        probe states (`probes.npz`, `probe_u_mix [V, S, E, P, A]`). Across seeds the
        prior's share is identical, so if the RL policies of every λ spread alike, the
        variance of the mixed action is Var(u_rl)/(1+λ)², i.e. the ratio to λ = 0 is
        (1+λ)^−2 (dashed). The measured ratios fall with λ by orders of magnitude, as
        predicted, but not exactly along the line: the prediction assumes that the RL
        policies of every λ spread equally across seeds, and policies trained under
        different λ do not (nor are the clipped actions linear in u_rl). With 3 seeds
        (fast mode) each variance is a rough estimate.
        """),
        code("""
        from corerl_jax import variance

        table = variance.scaling_table(variance.load_probes(OUT))
        points = " | ".join(f"after ep. {e + 1}" for e in table["episodes"])
        rows = [f"| λ | predicted | {points} |", "|---|---:|" + "---:|" * len(table["episodes"])]
        for lam, pred, ratio in zip(table["lams"], table["predicted"], table["ratio"]):
            rows.append(f"| {lam:g} | {pred:.3g} | " + " | ".join(f"{v:.3g}" for v in ratio) + " |")
        display(Markdown("\\n".join(rows)))
        display(Image(filename=str(OUT / "variance_scaling.png")))
        """),
        md("""
        From a shell: `python -m corerl_jax.stability --method robust --lams 0,1,2,4,8,16`
        prints the certificates (`--json`: one JSON object), `--method paper` the table of
        Theorem 2's radii and bounds; `python -m corerl_jax.plot DIR` redraws every figure
        of a sweep directory, `stability.png` (Fig. 4 redrawn) and `variance_scaling.png`
        included.
        """),
    ]
    return name, cells


# --------------------------------------------------------------------------- 04 car following
def car_following_nb():
    name = "04_car_following"
    cells = header("04 · Car following: real and generated traffic, collisions and headways", """
        The paper's second experiment (section 6.2, appendix E): five cars in one lane;
        cars 1–3 and 5 replay recorded human driving, the learner drives car 4 and should
        save fuel without coming close to car 3 (in front) or car 5 (behind). The prior is
        a bang-bang controller that balances the two gaps: safe but wasteful. The paper's
        data are not public; this project has a human-platoon **generator** and a loader
        for the real **OpenACC** recordings (JRC, ZalaZone track). See
        docs/car_following.md.
        """, name)
    cells += [
        md("""
        ## The data: generated and real

        The real data are read from `../shared/data/openacc-zalazone-human` next to the
        repository when that folder exists. Otherwise a small synthetic file in the same
        OpenACC CSV layout is written by `car_data.write_openacc_fixture` (vehicles placed
        on a road by the generator, E/N and gaps written from those positions, with a time
        gap, an empty cell and a negative spacing built in), so the notebook runs anywhere;
        its "real" statistics are then those of the generator. Each source becomes episodes
        `[N, 100, 15]`: 10 s at 10 Hz, x, v, a of the 5 cars. In the OpenACC files `IVS_i`
        is the gap between vehicle i and vehicle i + 1 behind it; every kept window passes
        a physics check (below).
        """),
        code("""
        from envs_jax import car_data

        REAL_DIR = ROOT.parent / "shared" / "data" / "openacc-zalazone-human"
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
        """),
        md("""
        **The physics check.** A gap changes at the speed difference of its own two cars:
        d(gap)/dt = v_front − v_back. Every source must obey it; the loader drops each
        window that does not (rms of the residual above 0.4 m/s) and counts it
        (`kinematics` below). A gap paired with the wrong cars would fail it: that is how
        the first reading of the OpenACC columns (gap to the car in FRONT) was found wrong.
        """),
        code("""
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
        """),
        md("""
        **Statistics.** Speeds, accelerations and headways (bumper-to-bumper gaps to the car
        in front) over all samples of all cars. The generator was built to look like human
        platoon driving (optimal velocity model with reaction delay behind a stochastic
        leader); the ZalaZone runs are a few test-track sessions, so they cover a narrower
        range of speeds.
        """),
        code("""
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
        display(Markdown("\\n".join(rows)))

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
        """),
        md("""
        ## The priors

        Both act on g = Kp·Δs + Kd·Δv, with Δs the difference of car 4's two gaps and Δv
        that of the relative speeds: g > 0 means car 4 is nearer car 5 than car 3.
        `bang_bang` (the paper's) accelerates at +2.5 m/s² when g > 0 and brakes at
        −5 m/s² when g < 0; `pd` is a saturated linear law on the same signal. Below, each
        prior alone on episodes drawn from each data set (`priors.car_following.evaluate_prior`,
        with the paper's random push when a gap is ≤ 6 m). The bang-bang prior keeps the
        gaps balanced but burns fuel jumping between its two levels: that is the waste the
        paper's learner removes. (docs/car_following.md has the 1000-episode table.)
        """),
        code("""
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
        display(Markdown("\\n".join(rows)))
        """),
        md("""
        ## A short DDPG sweep

        Fast mode: `configs/car_following_ddpg_cpu.yaml` (generated data, bang-bang
        prior, 50-40 networks) shrunk to 2 seeds × λ ∈ {0, 5} + adaptive λ, 100 episodes.
        `FAST = False`: the paper's `configs/car_following_ddpg.yaml` (6 seeds ×
        λ ∈ {0, 1, 2, 5, 10, 15} + adaptive, 2600 episodes). To train on the real
        recordings instead, set `SWEEP_DATA = real_source`.
        """),
        code(RUN_SWEEP),
        code("""
        SWEEP_DATA = "generated"  # or real_source: the OpenACC recordings
        if FAST:
            cfg = config.load(ROOT / "configs" / "car_following_ddpg_cpu.yaml")
            cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(
                cfg.sweep, seeds=2, lams=(0.0, 5.0), episodes=100, chunk_episodes=25))
        else:
            cfg = config.load(ROOT / "configs" / "car_following_ddpg.yaml")
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(
            cfg.env, params={**cfg.env.params, "data": SWEEP_DATA}))
        cols = run_sweep(cfg, OUT / "sweep")
        display(Image(filename=str(OUT / "sweep" / "improvement.png")))
        plot_means(cols)
        display(Markdown(results.summary_markdown(results.summarize(cols))))
        """),
        md("""
        **What to look for.** The paper (section 6.2): the regularised learners save fuel
        relative to the bang-bang prior without collisions, plain DDPG (λ = 0) does far
        worse, and λ ≈ 5 or adaptive λ is best. In fast mode (100 episodes) λ = 0 stays
        thousands below the prior, while λ = 5 is above it from the first episodes: mixing
        the bang-bang with an untrained actor's small actions already scales the prior's
        jumps by λ/(1+λ) = 5/6 and saves fuel, and DDPG adds to that within a few dozen
        episodes. Adaptive λ dips right after its warm-up (episode 51, when λ leaves 6 for
        the TD-error rule) and recovers. benchmarks/reports/car_following.md has the
        400-episode CPU study on both data sources.

        ## Collisions and headways

        Per-episode statistics of the mixed policy, with the prior alone on the same
        episode (same recorded traffic, same pushes) as the `prior_` columns:
        `collisions` counts steps × headways below 2 m, `min_front_headway` and
        `min_back_headway` are the smallest gaps in the episode, `fuel` the reward's fuel
        term.
        """),
        code("""
        variants = [r["variant"] for r in results.summarize(cols)]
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
        display(Markdown("\\n".join(rows)))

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
        """),
        md("""
        The prior keeps both gaps well away from the 2 m collision line. Plain DDPG
        (λ = 0) collides in every episode; its *negative* back gaps mean that the recorded
        car 5, which replays its recording and does not react (`follower: replay`, as in
        the paper), has driven through car 4 after car 4 braked. The regularised variants
        inherit the prior's gap keeping, with a few collisions while they learn (adaptive
        λ mostly just after its warm-up): the safety half of the paper's argument. The
        `follower: reactive` env option makes car 5 a driver model that reacts to car 4
        (docs/car_following.md).
        """),
    ]
    return name, cells

# --------------------------------------------------------------------------- 05 prior quality
def prior_quality_nb():
    name = "05_prior_quality"
    cells = header("05 · How bad can a control prior be? The prior's quality as a sweep axis", """
        The paper ends with an open question: how wrong can a control prior be and still
        help the learner? Here the prior's own quality becomes one more axis of the sweep.
        The cartpole's H∞ prior is synthesized from a crude model whose masses and pole
        length are off by `prior.model_error` (0: the true linearization; 0.6: the paper's
        crude model; 1.5: a prior that no longer stabilizes the true plant on its own).
        One sweep over model error × λ × seeds, in **one** compiled program, then
        `summary.csv` with bootstrap confidence intervals, the heatmaps, and how to read
        them. The full study is benchmarks/reports/prior_quality.md.
        """, name)
    cells += [
        code(RUN_SWEEP),
        md("""
        ## The priors alone

        One prior per model error, each synthesized on the host from its own crude model
        (`corerl_jax/priors/cartpole.py`). On the *true* cartpole: the spectral radius of
        the linearized closed loop (< 1: locally stable), whether it passes
        `check_stabilizes` (upright and converging from 189 initial states, docs/priors.md),
        and its mean return over 100-step episodes. The return degrades slowly with the
        error; stability is lost somewhere between 0.6 and 1.5.
        """),
        code("""
        from corerl_jax import stats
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
        display(Markdown("\\n".join(rows)))
        """),
        md("""
        ## One sweep over the prior's model error

        A grid axis is a config entry, `sweep.axes: {prior.model_error: [0, 0.6, 1.5]}`, or
        on the command line

            python -m corerl_jax.sweep configs/cartpole_ddpg_cpu.yaml \\
                --grid prior.model_error=0,0.6,1.5 --out runs/prior_quality

        The grid is axis values × variants (fixed λ values and adaptive) × seeds. Each
        value's prior is built on the host before anything compiles (a value that cannot
        be built is refused, naming it); the priors are stacked into one pytree and
        indexed per run inside the program, so there is still one compilation. Run *i* of
        every cell uses the same random keys (paired seeds). The same works for any traced
        hyperparameter of the learner, e.g. `--grid ddpg.actor_lr=1e-4,1e-3`.

        Fast mode: model error {0, 0.6, 1.5} × λ ∈ {0, 2, 8} + adaptive × 2 seeds, 100
        episodes. `FAST = False`: six model errors, the CPU config's λ ∈ {0, 1, 2, 4, 8, 16}
        + adaptive, 6 seeds and 400 episodes (on a GPU; about an hour on 2 CPU cores).
        """),
        code("""
        cfg = config.load(ROOT / "configs" / "cartpole_ddpg_cpu.yaml")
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
        """),
        md("""
        ## summary.csv: one row per cell, with 95 % bootstrap intervals

        `summary.csv` sits beside `results.csv`, one row per grid cell (axis values ×
        variant). Every number comes with a 95 % percentile-bootstrap interval over seeds
        (2000 resamples, stratified within the cell, fixed seed: the intervals are
        reproducible; `corerl_jax/stats.py`):

        - `final_mean`: the improvement over the prior of the **same** model error, averaged
          over each seed's last 10 % of episodes, then over seeds; `final_iqm`: the
          interquartile mean of the same per-seed numbers (robust to one bad seed);
        - `all_episode_std`: the spread of the improvement over all episodes of all seeds
          (the paper's measure of variance);
        - `poi_vs_lam0` and `poi_vs_prior`: the probability that a random seed of this cell
          ends above a random seed of λ = 0 at the same model error, or above the prior
          (0.5: no difference; ties count one half).

        The table below is that file read back. With fast mode's 2 seeds an interval is
        only the range of two values: use 5 or more seeds before believing one.
        """),
        code("""
        import csv


        def read_summary(path):
            \"\"\"summary.csv as a list of dicts: numbers as int or float (empty cell: NaN).\"\"\"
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
        """),
        md("""
        The sweep prints the same numbers as a compact table at the end, followed by a
        **λ recommendation** per model error: the fixed λ whose final improvement has the
        highest *lower* 95 % bound (a λ that is good on average but sometimes bad loses to
        one that is reliably good), with adaptive λ's bound beside it for comparison.
        """),
        code("""
        print(stats.format_table(stats.cell_summary(cols)))
        """),
        md("""
        ## The prior-quality figures

        `heatmap_prior.model_error.png` (drawn when a sweep has one axis): left, the final
        improvement of each fixed λ (rows) at each model error (columns); middle, the
        all-episode spread; right, the recommended λ against the model error. Read it
        column by column: every column has its own prior, so a column says which λ helps
        *that* prior most. λ = 0 (plain DDPG) never uses the prior, so its returns are the
        same in every column and its row shows how far the learner alone gets. It is often
        orders of magnitude worse than the rest, so the colour scale spans the λ > 0 rows
        only: the λ = 0 cells are clipped to the end of the scale and keep their true value
        as text.
        The spread falls with λ in every column (Theorem 1: the variance scales with
        (1/(1+λ))²).

        `axis_prior.model_error.png`: the same final improvement and spread as lines
        against the model error, one per variant, with the bootstrap bands shaded. A line
        above 0 whose band stays above 0 is a variant that reliably beats its prior.
        """),
        code("""
        display(Image(filename=str(OUT / "sweep" / "heatmap_prior.model_error.png")))
        display(Image(filename=str(OUT / "sweep" / "axis_prior.model_error.png")))
        """),
        md("""
        The usual Fig. 3 figures are drawn per axis point (`improvement_prior.model_error=0.6.png`,
        `lambda_tradeoff_prior.model_error=0.6.png`, ...), e.g. the worst prior's:
        """),
        code("""
        worst = f"prior.model_error={MODEL_ERRORS[-1]:g}"
        display(Image(filename=str(OUT / "sweep" / f"lambda_tradeoff_{worst}.png")))
        """),
        md("""
        ## A value that cannot be built

        A prior that cannot be synthesized at some value fails before anything compiles,
        with a message naming the value (here a relative error of −1.5: negative masses).
        """),
        code("""
        bad = dataclasses.replace(cfg, sweep=dataclasses.replace(
            cfg.sweep, axes={"prior.model_error": (0.0, -1.5)}))
        try:
            sweep.run(config.validate(bad))
        except config.ConfigError as e:
            print("ConfigError:", e)
        """),
        md("""
        ## What the full study found

        benchmarks/reports/prior_quality.md runs model error {0, 0.6, 1.5} × λ ∈ {0, 1, 2,
        4, 8, 16} + adaptive × 6 seeds for 200 episodes as one program (126 runs). In
        short: the prior helps up to the worst value tested, 1.5, where it no longer
        stabilizes the true plant on its own (every λ ≥ 1 ends some 27 000 above plain
        DDPG); the recommended λ falls from 4 (exact model) to 2 (0.6 and 1.5); and
        adaptive λ leans *more* on a worse prior (its mean λ rises from 8.8 to 9.5), ending
        at the prior's own level. Fast mode's 100 episodes and 2 seeds are too few to
        reproduce those numbers; the shape of the heatmap (λ = 0 far below, the spread
        falling with λ) shows already.
        """),
    ]
    return name, cells


# --------------------------------------------------------------------------- 06 your own system
def your_own_system_nb():
    name = "06_your_own_system"
    cells = header("06 · Your own system: an env and a prior from your code", """
        CORE-RL on a system nobody here wrote, without touching the package: an env
        written in this notebook, registered with `envs_jax.register`, a prior
        **synthesized from its simulator** (`prior.kind: lqr_from_sim`: a crude model with
        wrong masses and lengths, `jax.jacfwd` of the env's step at the upright
        equilibrium, the project's LQR synthesis, a check on the *true* simulator), and a
        sweep over λ by config alone. docs/extending.md is the full guide (a module of your
        own named by import path, `module:Class` / `module:factory`, works the same way).
        """, name)
    cells += [
        md("""
        ## The env: a torque-driven inverted pendulum

        `θ'' = (g/l) sin θ − b θ' + u/(m l²)`, explicit Euler with 0.05 s steps, torque
        clipped to ±5 N·m, reward −(θ² + 0.1 θ'²) per step, terminal when |θ| > 1 rad,
        40-step episodes from θ ~ U(−0.3, 0.3). A `PureEnv` reads its physics from
        `self.params` (a pytree), so a crude model is the same class with other params.
        """),
        code("""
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
        """),
        md("""
        ## A prior synthesized from the simulator

        `priors.from_sim.synthesize` builds the crude model (mass and length 50 % too large),
        finds the equilibrium by a short root-find, linearizes the step with `jax.jacfwd`,
        synthesizes LQR (`Q = I`, `R = 1`) and checks the prior alone on the TRUE pendulum
        from 64 initial states of the task's distribution. The upright pendulum is
        open-loop unstable (spectral radius > 1); the prior makes it stable.
        """),
        code("""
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
        """),
        md("""
        ## A sweep by config alone

        The config names the registered env and `prior.kind: lqr_from_sim`; the sweep
        builds and checks the prior itself (a prior that does not stabilize the true system
        is a config error, before anything compiles). Fast mode: 2 seeds × λ ∈ {0, 2, 8} +
        adaptive, 60 episodes, 32-32 networks; `FAST = False`: 6 seeds × the paper's λ
        values + adaptive, 300 episodes, 64-64 networks.
        """),
        code(RUN_SWEEP),
        code("""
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
        """),
        md("""
        ## brax tasks, and your own module

        brax's `inverted_pendulum` and `inverted_double_pendulum` are registered through
        `envs_jax/brax_adapter.py` (brax's reward and termination kept; the time limit a
        truncation): `configs/inverted_pendulum_ddpg_cpu.yaml` runs the paper's study on
        them with `lqr_from_sim` priors (benchmarks/reports/brax_tasks.md). Compiling a brax
        step takes a minute or two on a small CPU, so the cell below runs only with
        `FAST = False`.

        An env and a prior factory in a module of your own need no `register` call at all:
        `env.name: mypkg.mymodule:MyEnv`, `prior.kind: mypkg.mymodule:make_prior`.
        """),
        code("""
        if not FAST:
            brax_env = envs_jax.make("inverted_pendulum", episode_steps=200)
            d = from_sim.synthesize(brax_env, "lqr", model_error=0.3)
            print("brax inverted_pendulum: open-loop radius", round(d.open_loop_radius, 3))
            print(d.report.summary())
        """),
    ]
    return name, cells


BUILDERS = (quickstart, tradeoff, stability_nb, car_following_nb, prior_quality_nb,
            your_own_system_nb)


def build(name: str, cells: list):
    nb = new_notebook(cells=cells)
    nb.metadata["kernelspec"] = {"display_name": "Python 3", "language": "python",
                                 "name": "python3"}
    nb.metadata["language_info"] = {"name": "python"}
    nb.metadata["colab"] = {"provenance": []}
    for i, cell in enumerate(nb.cells):  # outputs cleared, no execution counts, stable ids
        cell["id"] = f"{name.split('_')[0]}-{i:02d}"
        if cell.cell_type == "code":
            cell.outputs, cell.execution_count = [], None
    nbformat.validate(nb)
    return nb


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out_dir = Path(argv[0]) if argv else HERE
    for builder in BUILDERS:
        name, cells = builder()
        nb = build(name, cells)
        path = out_dir / f"{name}.ipynb"
        nbformat.write(nb, path)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
