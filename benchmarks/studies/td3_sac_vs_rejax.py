"""Our TD3 and SAC against rejax's at λ = 0, at the same env-step budget, on two envs.

    python benchmarks/studies/td3_sac_vs_rejax.py [--steps 20000] [--seeds 5]
        [--envs cartpole,pendulum] [--algos td3,sac] [--quick]

``cartpole``: rejax (0.1.3) trains on our cartpole exposed as a gymnax env
(:func:`benchmarks.common.gymnax_cartpole` at λ = 0, so the executed action is the
learner's, clipped to ±10 N). ``pendulum``: gymnax's own Pendulum-v1, which we run through
our gymnax adapter (``gymnax:Pendulum-v1``, gymnax's ``step_env`` itself; ±2 N m, 200-step
episodes) and rejax directly (:func:`benchmarks.common.gymnax_five_tuple`); at λ = 0 our
prior is never mixed in (a zero one stands in). Matched on both sides: 64-64 ReLU
networks, the critics taking the action at their INPUT layer (``critic_action_layer: 1``,
rejax's and the TD3 and SAC papers' critic; ours defaults to DDPG's, the action at the
second layer), the actor's and critics' output layers at flax's default init
(``last_layer_init: default``, rejax's; ours defaults to DDPG's uniform ±3e-3), batch 64,
a buffer as large as the run (nothing overwritten), one env and
one gradient step per env step, one learning rate for every optimiser (rejax has one),
gamma 0.99, tau 0.005 (rejax's ``polyak`` 0.995), no gradient clipping, and the time
limit treated as a terminal state (rejax's gymnax 5-tuple has one ``done``; ours is set
to ``time_limit: terminal``). TD3: exploration noise 0.1, smoothing noise 0.2 clipped at
0.5 of the half-range (rejax's are in action units), actor and targets every 2nd update.
SAC: temperature learned from 1 towards a target entropy of −1 (rejax's
``-action_dim``), actor, critic and temperature each one step per env step.

TD3 on both sides acts uniformly at random for its first 65 env steps (rejax's, while its
global step is at most its ``fill_buffer`` of one batch; ours ``random_steps: 65``). SAC
on both sides takes the actor's step before the critics', the temperature's loss on
alpha and the log std clipped to [−10, 2] (rejax's; ours ``update_order: actor_first``,
``alpha_loss: alpha``, ``log_std: clip``, ``log_std_min: -10``).

What differs, left to each: rejax's TD3 actor maximises the mean of its two critics (ours
the first, as the TD3 paper); rejax samples its minibatches without replacement (ours
with).
The report's discussion has the experiments that showed which differences matter: the
critic's action layer on the cartpole; on Pendulum-v1 the critics' output-layer init, TD3's
uniform start, and SAC's update order, temperature loss and log-std clip together.

Both are scored the same way: the return of the final DETERMINISTIC policy (TD3's
actor, SAC's ``tanh`` of its mean) on our env at λ = 0 from 128 fixed random initial
states (one episode each), mean over the starts, then across seeds. The check: our
mean lies within rejax's 95 % interval of the mean (Student t) or above it. Writes
``benchmarks/reports/td3_sac_vs_rejax.md`` and ``benchmarks/results/td3_sac_vs_rejax.json``.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax
import jax.numpy as jnp
import numpy as np
from scipy import stats

import envs_jax
from benchmarks import common
from benchmarks.studies.reproduce_cartpole_ddpg import write_report as write_kept
from corerl_jax.learners import hparams
from corerl_jax.learners import sac as our_sac
from corerl_jax.learners import td3 as our_td3
from corerl_jax.priors.cartpole import cartpole_prior

ALGOS = ("td3", "sac")
DISCUSSION = "<!-- discussion: kept when the script rewrites this file -->"
ENVS = {"cartpole": "cartpole", "pendulum": "gymnax:Pendulum-v1"}  # study name -> our env
TITLES = {"cartpole": "the CORE-RL cartpole", "pendulum": "gymnax Pendulum-v1"}
N_EVAL = 128
SHARED = {"hidden": (64, 64), "batch": 64, "lr": 1e-3, "gamma": 0.99, "tau": 0.005,
          "critic_action_layer": 1, "last_layer_init": "default"}
# rejax's TD3 acts uniformly while its global step is <= fill_buffer (the batch): 65 steps
REJAX_TD3_UNIFORM_STEPS = SHARED["batch"] + 1
# rejax's SAC: the actor's step before the critics', the temperature's loss on alpha, and
# its log std clipped to [-10, 2]
REJAX_SAC = {"update_order": "actor_first", "alpha_loss": "alpha", "log_std": "clip",
             "log_std_min": -10.0}


def evaluate(env, policy, params) -> np.ndarray:
    """Mean return of the deterministic ``policy(params_s, obs [O]) -> [A]`` over the fixed
    starts of our ``env`` (one episode each, the action clipped to its bounds), for each
    seed's ``params`` (leading axis): ``[S]``."""
    x0 = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(7), N_EVAL))
    low = jnp.asarray(env.action_low, jnp.float32)
    high = jnp.asarray(env.action_high, jnp.float32)

    def episode(p, x):
        def step(es, _):
            u = jnp.clip(jnp.reshape(policy(p, es.obs), (env.action_size,)), low, high)
            es = env.step(es, u)
            return es, es.reward

        return jnp.sum(jax.lax.scan(step, env.reset_to(x), None, env.episode_steps)[1])

    f = jax.jit(jax.vmap(lambda p: jnp.mean(jax.vmap(lambda x: episode(p, x))(x0))))
    return np.asarray(f(params))


def make_env(name: str):
    """Our env for the study's ``name`` and the prior its learners are given (unused at
    λ = 0: the cartpole's H-infinity one, a zero one for the pendulum)."""
    env = envs_jax.make(ENVS[name])
    if name == "cartpole":
        return env, cartpole_prior("hinf")
    return env, lambda obs: jnp.zeros(env.action_size, jnp.float32)


def run_ours(algo: str, env_name: str, steps: int, seeds: int):
    """Our learner, every seed in one vmapped program: (final returns [S], seconds)."""
    env, prior = make_env(env_name)
    common_cfg = {"hidden": SHARED["hidden"], "buffer_size": steps,
                  "batch_size": SHARED["batch"], "time_limit": "terminal",
                  "actor_lr": SHARED["lr"], "critic_lr": SHARED["lr"],
                  "gamma": SHARED["gamma"], "tau": SHARED["tau"],
                  "critic_action_layer": SHARED["critic_action_layer"],
                  "last_layer_init": SHARED["last_layer_init"]}
    if algo == "td3":
        cfg = our_td3.TD3Config.create(**common_cfg, exploration_noise=0.1, policy_noise=0.2,
                                       noise_clip=0.5, policy_delay=2,
                                       random_steps=REJAX_TD3_UNIFORM_STEPS)
        agent = our_td3.TD3(env, cfg, eval_every=0)
    else:
        cfg = our_sac.SACConfig.create(**common_cfg, alpha_lr=SHARED["lr"], alpha=1.0,
                                       target_entropy_per_dim=-1.0, **REJAX_SAC)
        agent = our_sac.SAC(env, cfg, eval_every=0)
    hp = hparams(cfg, lam=0.0, adaptive=0.0, lam_warmup=0.0, warmup_episodes=0)
    episodes = max(steps // env.episode_steps, 1)
    keys = jax.random.split(jax.random.PRNGKey(100), seeds)
    t0 = time.perf_counter()
    actors = jax.jit(jax.vmap(lambda k: agent.train(k, hp, prior, episodes)[0].actor))(keys)
    actors = jax.block_until_ready(actors)
    return evaluate(env, agent.policy, actors), time.perf_counter() - t0


def _no_eval(algo, ts, rng):
    return jnp.zeros(())


def run_rejax(algo: str, env_name: str, steps: int, seeds: int):
    """rejax's learner on the same env as gymnax's, seeds vmapped: (final returns [S],
    seconds)."""
    import rejax

    if env_name == "cartpole":
        env = common.gymnax_cartpole(0.0)
        params = env.default_params
    else:
        env, params = common.gymnax_five_tuple(ENVS[env_name].split(":", 1)[1])
    act = {"activation": "relu"}
    base = {"env": env, "env_params": params, "total_timesteps": steps,
            "eval_freq": steps, "skip_initial_evaluation": True, "num_envs": 1,
            "buffer_size": steps, "fill_buffer": SHARED["batch"],
            "batch_size": SHARED["batch"], "learning_rate": SHARED["lr"],
            "gamma": SHARED["gamma"], "polyak": 1 - SHARED["tau"]}
    half = float(np.asarray(env.action_space(params).high).reshape(-1)[0])  # symmetric
    if algo == "td3":
        a = rejax.TD3.create(**base, policy_delay=2, exploration_noise=0.1 * half,
                             target_noise=0.2 * half, target_noise_clip=0.5 * half,
                             actor_kwargs=dict(act), critic_kwargs=dict(act))

        def policy(p, obs):
            return a.actor.apply(p, obs[None])[0]
    else:
        a = rejax.SAC.create(**base, agent_kwargs=dict(act), hidden_layer_sizes=(64, 64))

        def policy(p, obs):
            loc = a.actor.apply(p, obs[None], method="_action_dist").loc[0]
            return a.actor.action_loc + jnp.tanh(loc) * a.actor.action_scale
    a = a.replace(eval_callback=_no_eval)
    keys = jax.random.split(jax.random.PRNGKey(200), seeds)
    t0 = time.perf_counter()
    ts = jax.block_until_ready(jax.jit(jax.vmap(lambda k: a.train(k)[0]))(keys))
    return evaluate(make_env(env_name)[0], policy, ts.actor_ts.params), time.perf_counter() - t0


def interval(v: np.ndarray) -> tuple[float, float]:
    """The 95 % Student-t interval of the mean of ``v`` (n >= 2)."""
    n = len(v)
    t = stats.t.ppf(0.975, n - 1)
    half = t * np.std(v, ddof=1) / np.sqrt(n)
    return float(np.mean(v) - half), float(np.mean(v) + half)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=20_000, help="env steps per run")
    p.add_argument("--seeds", type=int, default=5)
    p.add_argument("--pendulum-seeds", type=int, default=None, help="seeds on Pendulum-v1"
                   " (default --seeds): its returns are bimodal, so 5 seeds give a"
                   " meaningless interval")
    p.add_argument("--algos", default=",".join(ALGOS))
    p.add_argument("--envs", default=",".join(ENVS), help=f"some of {list(ENVS)}")
    p.add_argument("--quick", action="store_true", help="seconds: 2 seeds x 300 steps,"
                   " checks the script, not the numbers")
    p.add_argument("--out", type=Path, default=common.ROOT / "benchmarks")
    args = p.parse_args(argv)
    if args.quick:
        args.steps, args.seeds, args.pendulum_seeds = 300, 2, None
    envs = args.envs.split(",")
    unknown = sorted(set(envs) - set(ENVS))
    if unknown:
        p.error(f"--envs: unknown {unknown}; expected some of {list(ENVS)}")
    if "pendulum" in envs and importlib.util.find_spec("gymnax") is None:
        print("gymnax: not installed (pip install gymnax); the Pendulum-v1 check is skipped",
              flush=True)
        envs.remove("pendulum")
    has_rejax = importlib.util.find_spec("rejax") is not None
    if not has_rejax:
        print("rejax: not installed (pip install rejax); its side is skipped", flush=True)
    seeds_of = dict.fromkeys(envs, args.seeds)
    if args.pendulum_seeds is not None and "pendulum" in envs:
        seeds_of["pendulum"] = args.pendulum_seeds
    record = {"steps": args.steps, "seeds": args.seeds, "seeds_per_env": seeds_of,
              "shared": SHARED, "envs": {}}
    for env_name in envs:
        rows = record["envs"][env_name] = {}
        n_seeds = seeds_of[env_name]
        for algo in args.algos.split(","):
            la = os.getloadavg()[0]
            ours, t_ours = run_ours(algo, env_name, args.steps, n_seeds)
            r = {"ours": ours.tolist(), "ours_seconds": t_ours, "load_before": la}
            print(f"{env_name} {algo} ours: {np.mean(ours):.1f} ± {np.std(ours):.1f}"
                  f" ({t_ours:.0f} s, load {la:.1f})", flush=True)
            if has_rejax:
                theirs, t_theirs = run_rejax(algo, env_name, args.steps, n_seeds)
                lo, hi = interval(theirs)
                r |= {"rejax": theirs.tolist(), "rejax_seconds": t_theirs,
                      "rejax_ci95": [lo, hi], "passes": bool(np.mean(ours) >= lo)}
                print(f"{env_name} {algo} rejax: {np.mean(theirs):.1f} ± {np.std(theirs):.1f}"
                      f" (95 % CI [{lo:.1f}, {hi:.1f}], {t_theirs:.0f} s)", flush=True)
            r["load_after"] = os.getloadavg()[0]
            rows[algo] = r
    write_report(args, record, has_rejax)
    return 0


def welch_interval(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """The 95 % interval of ``mean(a) - mean(b)`` (Welch: unequal variances, the
    Welch-Satterthwaite degrees of freedom)."""
    va, vb = np.var(a, ddof=1) / len(a), np.var(b, ddof=1) / len(b)
    dof = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    t = stats.t.ppf(0.975, dof)
    half = t * np.sqrt(va + vb)
    d = float(np.mean(a) - np.mean(b))
    return d - half, d + half


def _table(rows: dict) -> list[str]:
    """The markdown table of one env's learners."""
    lines = ["| learner | corerl-jax | rejax | rejax 95 % CI of the mean | ours within or"
             " above | ours − rejax, 95 % CI (Welch) |", "|---|---|---|---|---|---|"]
    for algo, r in rows.items():
        ours = np.asarray(r["ours"])
        if "rejax" in r:
            th, (lo, hi) = np.asarray(r["rejax"]), r["rejax_ci95"]
            dlo, dhi = welch_interval(ours, th)
            cells = (f"{th.mean():.1f} ± {th.std():.1f}", f"[{lo:.1f}, {hi:.1f}]",
                     "yes" if r["passes"] else "**no**", f"[{dlo:.1f}, {dhi:.1f}]")
        else:
            cells = ("not run", "", "", "")
        lines.append(f"| {algo.upper()} | {ours.mean():.1f} ± {ours.std():.1f} | "
                     + " | ".join(cells) + " |")
    secs = "; ".join(f"{a.upper()} ours {r['ours_seconds']:.0f} s"
                     + (f", rejax {r['rejax_seconds']:.0f} s" if "rejax_seconds" in r else "")
                     + f" (1-min load {r['load_before']:.1f} → {r['load_after']:.1f})"
                     for a, r in rows.items())
    return [*lines, "", "Wall time (compile included, all seeds in one program per side):"
            f" {secs}.", ""]


def write_report(args, record, has_rejax: bool) -> None:
    (args.out / "results").mkdir(parents=True, exist_ok=True)
    (args.out / "reports").mkdir(parents=True, exist_ok=True)
    (args.out / "results" / "td3_sac_vs_rejax.json").write_text(json.dumps(record, indent=1))
    cmd = " --quick" if args.quick else f" --steps {args.steps} --seeds {args.seeds}"
    if set(record["envs"]) != set(ENVS):
        cmd += f" --envs {','.join(record['envs'])}"
    if args.pendulum_seeds is not None and "pendulum" in record["envs"]:
        cmd += f" --pendulum-seeds {args.pendulum_seeds}"
    per_env = ", ".join(f"{n} on {TITLES[e]}" for e, n in record["seeds_per_env"].items())
    lines = ["# Our TD3 and SAC against rejax's at λ = 0: cartpole and Pendulum-v1", "",
             f"Generated by `python benchmarks/studies/td3_sac_vs_rejax.py{cmd}` on"
             f" {platform.processor() or platform.machine()}, {jax.devices()[0].platform},"
             f" jax {jax.__version__}.", "",
             f"Score: the final deterministic policy's mean return over {N_EVAL} fixed random"
             f" starts after {args.steps:,} env steps per run; mean ± std across"
             f" seeds ({per_env}). Both sides' networks are the same (the critics take"
             " the action at their input layer, every output layer at flax's default"
             " init). Settings, and what differs: see the script's docstring. A shared"
             " machine; benchmarks/speed/ has the controlled speed measurements.", ""]
    if not has_rejax:
        lines += ["rejax: not installed; only our side ran.", ""]
    if "pendulum" not in record["envs"] and "pendulum" in args.envs.split(","):
        lines += ["gymnax: not installed; the Pendulum-v1 check is skipped.", ""]
    for env_name, rows in record["envs"].items():
        lines += [f"## {TITLES[env_name]}", "", *_table(rows)]
    path = args.out / "reports" / "td3_sac_vs_rejax.md"
    write_kept(path, "\n".join(lines), DISCUSSION)
    print(f"wrote {path}")


if __name__ == "__main__":
    raise SystemExit(main())
