"""Our PPO against brax's own PPO on our cartpole, at the same environment-step budget.

    python benchmarks/studies/ppo_vs_brax.py [--steps 200000] [--seeds 4] [--lams 0,4]

brax's trainer (``brax.training.agents.ppo.train``) runs our ``CartPoleEnv`` through the
brax ``Env`` interface; for lambda > 0 a small brax wrapper applies the prior:
``u = clip(mix(10 a, u_prior(s), lambda))`` with brax's action ``a`` in [-1, 1] (its
tanh-squashed Gaussian) scaled to the +-10 N force range (at lambda = 0 the same wrapper
only scales). Settings are matched where both expose them: 10 parallel environments,
1000 steps per update (brax: 10 x 10-step unrolls per env), minibatches of 100 samples,
10 epochs, lr 1e-3, gamma 0.98, GAE 0.95, clip 0.1, value coefficient 0.5, no entropy
bonus, no value clipping (brax's default). Left to each its own: the policy's distribution
(ours: Gaussian with state-independent log std around a tanh mean; brax: tanh-squashed
Gaussian with a learned state-dependent scale) and reward scaling (ours: running std;
brax: a constant factor, 0.05 here) and the time limit (ours bootstraps through V at
the last step; brax masks that step out of its GAE, bootstrapping the earlier ones).

Both are scored the same way: the mean return of the DETERMINISTIC policy (mixed with
the prior at the same lambda) over 128 random initial states, minus the prior's mean
return over 4096 random initial states. Writes ``benchmarks/reports/ppo_vs_brax.md`` and
``benchmarks/results/ppo_vs_brax.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import sys
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax
import jax.numpy as jnp
import numpy as np

import envs_jax
from benchmarks.common import ROOT
from benchmarks.studies.reproduce_cartpole_ddpg import write_report as write_kept
from corerl_jax.learners import hparams
from corerl_jax.learners import ppo as ours
from corerl_jax.learners.rollout import EVAL, prior_rollout
from corerl_jax.mixing import mix
from corerl_jax.priors.cartpole import cartpole_prior

with contextlib.redirect_stdout(io.StringIO()):  # mujoco prints about optional 'warp'
    from brax.envs.base import Wrapper
    from brax.training.agents.ppo import train as brax_ppo

N_ENVS, EPISODE = 10, 100
DISCUSSION = "<!-- discussion: kept when the script rewrites this file -->"
STEPS_PER_UPDATE = N_ENVS * EPISODE
N_EVAL = 128


class PriorMixing(Wrapper):
    """brax wrapper: action ``a`` in [-1, 1] -> ``clip(mix(u_max a, u_prior(obs), lam))``."""

    def __init__(self, env, prior, lam: float):
        super().__init__(env)
        self.prior, self.lam = prior, lam
        self.u_max = env.action_high

    def step(self, state, action):
        u = mix(self.u_max * action, self.prior(state.obs), self.lam)
        return self.env.step(state, jnp.clip(u, -self.u_max, self.u_max))


def prior_baseline(env, prior, n: int = 4096) -> float:
    x0s = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(123), n))
    ret, _ = jax.jit(jax.vmap(lambda x0: prior_rollout(env, prior, x0, env.action_low,
                                                       env.action_high)))(x0s)
    return float(jnp.mean(ret))


def run_brax(env, prior, lam: float, steps: int, seed: int, n_evals: int):
    """brax PPO on the wrapped env; returns (eval curve [(steps, return)], train seconds)."""
    wrapped = PriorMixing(env, prior, lam)
    curve = []
    t0 = time.perf_counter()
    brax_ppo.train(
        environment=wrapped, num_timesteps=steps, episode_length=EPISODE, num_envs=N_ENVS,
        learning_rate=1e-3, entropy_cost=0.0, discounting=0.98, unroll_length=10,
        batch_size=10, num_minibatches=10, num_updates_per_batch=10, gae_lambda=0.95,
        clipping_epsilon=0.1, vf_loss_coefficient=0.5, reward_scaling=0.05,
        normalize_observations=False, num_evals=n_evals,
        num_eval_envs=N_EVAL, deterministic_eval=True, seed=seed,
        progress_fn=lambda step, m: curve.append((int(step), float(m["eval/episode_reward"]))),
    )
    return curve, time.perf_counter() - t0


def run_ours(env, prior, lams: list[float], steps: int, seeds: int, n_evals: int,
             init_log_std: float = 0.0):
    """Our PPO, every (lambda, seed) in one vmapped program; eval curves [L, S, n_evals]."""
    agent = ours.PPO(env, ours.PPOConfig.create(n_envs=N_ENVS, minibatch_size=100, epochs=10,
                                                clip_value=False), eval_every=0)
    base = {"adaptive": 0.0, "lam_max": 10.0, "lam_c": 0.2, "lam_warmup": 10.0,
            "warmup_episodes": 0.0, "lr": 1e-3, "gamma": 0.98, "gae_lambda": 0.95,
            "clip_eps": 0.1, "vf_coef": 0.5, "ent_coef": 0.0, "init_log_std": init_log_std,
            "max_grad_norm": 0.0}
    grid = [(lam, s) for lam in lams for s in range(seeds)]
    hp = jax.tree.map(lambda *x: jnp.stack(x),
                      *[hparams(agent.config, lam=lam, **base) for lam, _ in grid])
    keys = jnp.stack([jax.random.PRNGKey(1000 + s) for _, s in grid])
    n_iters = steps // STEPS_PER_UPDATE
    per_eval = max(n_iters // (n_evals - 1), 1)
    x_eval = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(7), N_EVAL))

    big = ours.PPO(env, ours.PPOConfig.create(n_envs=N_EVAL), eval_every=0)  # 128 envs

    def evaluate(ts, h):
        keys_t = jnp.zeros((EPISODE, N_EVAL, 2), jnp.uint32)
        _, acc = big.rollout(ts, h, prior, x_eval, keys_t, jnp.full((N_EVAL,), 10**6),
                             kind=EVAL)
        return jnp.mean(acc["ret"])

    def one_run(key, h):
        ts = agent.init(key, h)

        def block(ts, b):
            eps = b * per_eval * N_ENVS + jnp.arange(per_eval * N_ENVS)
            ts, _ = agent.run_chunk(ts, h, prior, eps, 10**9)
            return ts, evaluate(ts, h)

        first = evaluate(ts, h)
        ts, curve = jax.lax.scan(block, ts, jnp.arange(n_evals - 1))
        return jnp.concatenate([first[None], curve])

    f = jax.jit(jax.vmap(one_run))
    t0 = time.perf_counter()
    compiled = f.lower(keys, hp).compile()
    t_compile = time.perf_counter() - t0
    t0 = time.perf_counter()
    curves = np.asarray(jax.block_until_ready(compiled(keys, hp)))
    t_run = time.perf_counter() - t0
    x = np.arange(n_evals) * per_eval * STEPS_PER_UPDATE
    return x, curves.reshape(len(lams), seeds, n_evals), t_compile, t_run


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=200_000, help="env steps per run")
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--lams", default="0,4")
    p.add_argument("--evals", type=int, default=11)
    p.add_argument("--ours-init-log-std", default="0,1.67",
                   help="initial log std(s) of our policy, in newtons (0: the reference's"
                        " 1 N; 1.67: 5.3 N, the force spread of brax's initial policy)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks")
    p.add_argument("--from-json", type=Path, help="redraw the report from a saved"
                   " results/ppo_vs_brax.json instead of training")
    args = p.parse_args(argv)
    if args.from_json:
        return redraw(args)
    lams = [float(x) for x in args.lams.split(",")]
    env, prior = envs_jax.make("cartpole"), cartpole_prior("hinf")
    baseline = prior_baseline(env, prior)
    print(f"prior alone: mean return {baseline:.1f} over 4096 random starts", flush=True)

    record = {"prior_mean_return": baseline, "steps": args.steps, "seeds": args.seeds,
              "lams": lams, "ours": {}, "brax": {}, "seconds": {}}
    ours = {}  # label -> (x, curves [L, S, n] relative to the prior)
    for log_std in (float(v) for v in args.ours_init_log_std.split(",")):
        label = f"corerl-jax PPO, σ0 = {np.exp(log_std):.1f} N"
        x, c, tc, tr = run_ours(env, prior, lams, args.steps, args.seeds, args.evals, log_std)
        ours[label] = (x, c - baseline)
        record["ours"][label] = {f"{lam:g}": (c[i] - baseline).tolist()
                                 for i, lam in enumerate(lams)} | {"x": x.tolist()}
        record["seconds"][label] = {"compile": tc, "run": tr}
        print(f"{label}: compile {tc:.1f} s, run {tr:.1f} s for {len(lams) * args.seeds} runs;"
              " final " + ", ".join(f"λ={lam:g} {np.mean(c[i, :, -1] - baseline):+.1f}"
                                    for i, lam in enumerate(lams)), flush=True)
    brax_curves, brax_seconds = {}, []
    for lam in lams:
        for s in range(args.seeds):
            curve, secs = run_brax(env, prior, lam, args.steps, s, args.evals)
            brax_curves[(lam, s)] = [(st, r - baseline) for st, r in curve]
            brax_seconds.append(secs)
            print(f"brax lam={lam:g} seed {s}: final {curve[-1][1] - baseline:+.1f}"
                  f" ({secs:.0f} s incl. compile)", flush=True)
        record["brax"][f"{lam:g}"] = [brax_curves[(lam, s)] for s in range(args.seeds)]
    record["seconds"]["brax_total"] = float(sum(brax_seconds))
    write_report(args.out, record, ours, brax_curves, baseline, lams, args)
    return 0


def redraw(args) -> int:
    """The report again from a saved JSON record (same numbers, no training)."""
    record = json.loads(args.from_json.read_text())
    lams, baseline = record["lams"], record["prior_mean_return"]
    args.steps, args.seeds = record["steps"], record["seeds"]
    args.lams = ",".join(f"{lam:g}" for lam in lams)
    ours = {}
    for label, d in record["ours"].items():
        ours[label] = (np.asarray(d["x"]), np.stack([np.asarray(d[f"{lam:g}"]) for lam in lams]))
    brax_curves = {(lam, s): [tuple(p) for p in record["brax"][f"{lam:g}"][s]]
                   for lam in lams for s in range(args.seeds)}
    write_report(args.out, record, ours, brax_curves, baseline, lams, args)
    return 0


def _fmt(v: np.ndarray) -> str:
    return f"{np.mean(v):+.1f} ± {np.std(v):.1f}"


def write_report(out: Path, record, ours, brax_curves, baseline, lams, args):
    import platform

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "results").mkdir(parents=True, exist_ok=True)
    (out / "reports").mkdir(parents=True, exist_ok=True)
    (out / "results" / "ppo_vs_brax.json").write_text(json.dumps(record, indent=1))
    fig, axes = plt.subplots(1, len(lams), figsize=(5 * len(lams), 3.6), squeeze=False)
    finals = {}
    for i, lam in enumerate(lams):
        ax = axes[0, i]
        lows = []
        for label, (x, c) in ours.items():
            m, sd = c[i].mean(0), c[i].std(0)
            ax.plot(x, m, label=label)
            ax.fill_between(x, m - sd, m + sd, alpha=0.2)
            finals[(label, lam)] = c[i, :, -1]
            lows.append(m.min())
        b = np.array([[r for _, r in brax_curves[(lam, k)]] for k in range(args.seeds)])
        bx = np.array([st for st, _ in brax_curves[(lam, 0)]])
        ax.plot(bx, b.mean(0), label="brax PPO", color="k")
        ax.fill_between(bx, b.mean(0) - b.std(0), b.mean(0) + b.std(0), alpha=0.15, color="k")
        finals[("brax PPO", lam)] = b[:, -1]
        lows.append(b.mean(0).min())
        ax.axhline(0, color="k", ls="--", lw=0.8)
        ax.set_title(f"λ = {lam:g}")
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_formatter(lambda v, _: f"{v / 1000:g}k")
        ax.set_ylabel("eval return − prior return")
        ax.set_ylim(max(min(lows) * 1.1, -3000), None)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "reports" / "ppo_vs_brax.png", dpi=100)
    labels = [*ours, "brax PPO"]
    lines = [
        "# Our PPO against brax's PPO on the CORE-RL cartpole",
        "",
        f"Generated by `python benchmarks/studies/ppo_vs_brax.py --steps {args.steps} --seeds"
        f" {args.seeds} --lams {args.lams} --ours-init-log-std {args.ours_init_log_std}` on"
        f" {platform.processor() or platform.machine()}, {jax.devices()[0].platform},"
        f" jax {jax.__version__}.",
        "",
        "Score: deterministic policy (mixed with the H∞ prior at the same λ) over 128 random"
        " initial states, minus the prior's own mean return"
        f" ({baseline:.1f} over 4096 random starts), after {args.steps:,} environment steps;"
        " mean ± std across seeds. Settings and what differs: see the script's docstring.",
        "",
        "| λ | " + " | ".join(labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for lam in lams:
        lines.append(f"| {lam:g} | " + " | ".join(_fmt(finals[(lb, lam)]) for lb in labels)
                     + " |")
    secs = record["seconds"]
    ours_secs = "; ".join(f"{lb}: {secs[lb]['run']:.0f} s (+ {secs[lb]['compile']:.0f} s"
                          " compile)" for lb in ours)
    lines += ["", f"Wall time, all runs of a setting in one program: {ours_secs}. brax:"
              f" {secs['brax_total']:.0f} s for its runs one after another (compile included)."
              " Timings come from a shared 2-core machine; see benchmarks/speed/ for controlled"
              " speed measurements.", "", "![learning curves](ppo_vs_brax.png)", ""]
    path = out / "reports" / "ppo_vs_brax.md"
    write_kept(path, "\n".join(lines), DISCUSSION)
    print(f"wrote {path}")


if __name__ == "__main__":
    raise SystemExit(main())
