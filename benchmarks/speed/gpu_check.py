"""A GPU check, ready for the first GPU: does a GPU sweep agree with a CPU one, and how fast?

    python benchmarks/speed/gpu_check.py              # on a machine with a GPU: about 5 minutes
    python benchmarks/speed/gpu_check.py --dry-run    # anywhere: tiny sizes, CPU only (the test)

Writes ``benchmarks/results/gpu.md`` (and ``gpu.json``) with:

1. **Agreement.** The first chunk of the CPU default grid (``configs/cartpole_ddpg_cpu.yaml``)
   on the GPU and on the CPU with the same seeds: the first episodes' start states and
   the prior's actions there (the same random keys on both: they must agree to float32
   rounding), the prior's returns of every episode (they depend on the start states and
   the prior only, not on learning), and the statistics of the learners' returns per
   variant (learning amplifies rounding, so these agree only statistically: the
   difference of the means against its standard error).
2. **Throughput.** Env steps/s of that grid on both, and of the paper config
   (``configs/cartpole_ddpg.yaml``: 400-300 networks, a 1e6 buffer, 42 runs) on the GPU.
3. **ETA.** The paper-scale study's time (1500 episodes) from its first chunks.
4. **Memory.** The GPU's peak memory in use against the sweep's own estimate
   (``Plan.estimate_bytes``).

Each platform runs in a subprocess of its own (``JAX_PLATFORMS``), through the library's
``corerl_jax.sweep.run``, without the compile caches (compile times are measured; the
dry run uses them, to be quick). Without
a GPU it refuses unless ``--dry-run`` (tiny configs, the "GPU" column is the CPU again:
the numbers mean nothing, the code path is the one a GPU takes).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.common import RESULTS, ROOT

GRID_CONFIG = "configs/cartpole_ddpg_cpu.yaml"
PAPER_CONFIG = "configs/cartpole_ddpg.yaml"
PAPER_CHUNKS = 2  # chunks of the paper study timed for its ETA
# Agreement thresholds: keys and float32 arithmetic of a few operations (start states,
# prior actions), 100 steps of stabilized dynamics (prior returns), and the statistics.
TOL_EXACT, TOL_ROLLOUT, Z_MAX = 1e-6, 1e-4, 3.0
TINY = {"sweep": {"seeds": 2, "lams": [0, 4], "adaptive": True},
        "ddpg": {"hidden": [16, 16], "buffer_size": 1000, "batch_size": 16}}


def _merge(base: dict, changes: dict) -> dict:
    out = dict(base)
    for k, v in changes.items():
        out[k] = _merge(out.get(k, {}), v) if isinstance(v, dict) else v
    return out


def specs(dry_run: bool) -> dict:
    """The two studies as ``{name: (config path, changes to its dict)}``."""
    if dry_run:
        return {"grid": (GRID_CONFIG, _merge(TINY, {"sweep": {"episodes": 2,
                                                               "chunk_episodes": 2}})),
                # the same program as "grid" (one compile, then the cache's)
                "paper": (PAPER_CONFIG, _merge(TINY, {"sweep": {"chunk_episodes": 2}}))}
    return {"grid": (GRID_CONFIG, {}), "paper": (PAPER_CONFIG, {})}


def load_config(path: str, changes: dict):
    """The config at ``path`` with ``changes`` merged into its dict, validated."""
    from corerl_jax import config as config_lib

    d = config_lib.to_dict(config_lib.load(ROOT / path))
    return config_lib.from_dict(_merge(d, changes))


def first_chunk(cfg, n_chunks: int = 1):
    """``cfg`` cut to its first ``n_chunks`` chunks (the study's total kept aside)."""
    from corerl_jax import config as config_lib

    d = config_lib.to_dict(cfg)
    d["sweep"]["episodes"] = n_chunks * min(d["sweep"]["chunk_episodes"], d["sweep"]["episodes"])
    return config_lib.from_dict(d)


def first_starts(cfg) -> dict:
    """Per seed: the first episode's start state, the prior's action there and the prior's
    return from it, as the learner derives them (``run_episode``'s key split)."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from corerl_jax import grid as grid_lib
    from corerl_jax import sweep
    from corerl_jax.learners.rollout import prior_rollout

    env = sweep.make_env(cfg)
    prior = sweep.make_prior(cfg, env)
    agent = sweep.make_agent(cfg, env)
    hp = jax.tree.map(lambda x: x[0], grid_lib.hparams(cfg, grid_lib.variants(cfg)[:1]))

    def one(i):
        ts = agent.init(grid_lib.run_key(cfg.sweep.seed, i), hp)
        _, k_reset, _ = jax.random.split(ts.key, 3)
        x0 = env.sample_initial_state(k_reset)
        ret = prior_rollout(env, prior, x0, env.action_low, env.action_high)[0]
        return x0, prior(env.observe(x0)), ret

    x0, u, ret = jax.jit(jax.vmap(one))(jnp.arange(cfg.sweep.seeds))
    return {"x0": np.asarray(x0).tolist(), "u_prior": np.asarray(u).tolist(),
            "prior_return": np.asarray(ret).tolist()}


def run_study(cfg, compile_cache: bool = False) -> dict:
    """One sweep in this process: timings, steps/s, the estimate, the returns.

    Without ``compile_cache`` (a real check) the compile times are measured, not loaded.
    """
    import jax
    import numpy as np

    from corerl_jax import sweep

    t0 = time.perf_counter()
    out = sweep.run(cfg, progress=False, log=lambda *_: None, compile_cache=compile_cache)
    wall = time.perf_counter() - t0
    env = sweep.make_env(cfg)
    plan = sweep.make_plan(cfg, sweep.make_agent(cfg, env))
    chunk = min(cfg.sweep.chunk_episodes, cfg.sweep.episodes)
    stats = jax.devices()[0].memory_stats() or {}
    return {
        "device": f"{jax.devices()[0].platform} ({jax.devices()[0].device_kind})",
        "runs": plan.n_runs, "episodes": cfg.sweep.episodes, "chunk_episodes": chunk,
        "variants": [v.name for v in out.variants],
        "setup_s": out.setup_seconds, "compile_s": out.compile_seconds,
        "run_s": out.run_seconds, "wall_s": wall, "env_steps": out.env_steps,
        "steps_per_s": out.env_steps / max(out.run_seconds, 1e-9),
        "estimate_bytes": plan.estimate_bytes,
        "peak_bytes": stats.get("peak_bytes_in_use"),
        # [V, S, E] per metric (one axis point here)
        "episode_return": np.asarray(out.metrics["episode_return"]).tolist(),
        "prior_return": np.asarray(out.metrics["prior_return"]).tolist(),
    }


def worker(names: list[str], dry_run: bool) -> dict:
    """What one platform measures (``--worker``): the studies in ``names``, in order."""
    import jax

    result = {"platform": jax.devices()[0].platform}
    for name in names:
        path, changes = specs(dry_run)[name]
        cfg = load_config(path, changes)
        if name == "paper":  # first: the largest, so the peak memory is its own
            study = run_study(first_chunk(cfg, PAPER_CHUNKS), compile_cache=dry_run)
            study["study_episodes"] = cfg.sweep.episodes
            result["paper"] = study
        else:
            result["grid"] = run_study(first_chunk(cfg), compile_cache=dry_run)
            result["starts"] = first_starts(cfg)
    return result


def run_worker(platform: str, names: list[str], dry_run: bool, timeout_s: float) -> dict:
    """:func:`worker` in a subprocess on ``platform`` ("cpu" or "" for jax's default)."""
    env = dict(os.environ)
    env.pop("JAX_PLATFORMS", None)
    if platform:
        env["JAX_PLATFORMS"] = platform
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", ",".join(names)]
    if dry_run:
        cmd.append("--dry-run")
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=timeout_s, check=False)
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not lines:
        tail = " | ".join(res.stderr.strip().splitlines()[-3:])
        raise RuntimeError(f"the {platform or 'default'} worker failed (exit"
                           f" {res.returncode}): {tail}")
    return json.loads(lines[-1])


def max_rel(a, b) -> float:
    """Largest ``|a - b| / max(|b|, 1)`` (NaN where both are NaN counts as equal)."""
    import numpy as np

    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    both_nan = np.isnan(a) & np.isnan(b)
    d = np.where(both_nan, 0.0, np.abs(a - b) / np.maximum(np.abs(b), 1.0))
    return float(np.nanmax(np.where(np.isnan(d), np.inf, d))) if d.size else 0.0


def return_stats(dev: dict, cpu: dict) -> list[dict]:
    """Per variant: mean return (per-seed means over the chunk) on both and ``z``, the
    difference of the means over its standard error."""
    import numpy as np

    rows = []
    a, b = np.asarray(dev["episode_return"]), np.asarray(cpu["episode_return"])
    for v, label in enumerate(dev["variants"]):
        sa, sb = np.nanmean(a[v], axis=-1), np.nanmean(b[v], axis=-1)  # [S]
        se = np.sqrt(np.var(sa, ddof=1) / sa.size + np.var(sb, ddof=1) / sb.size) \
            if sa.size > 1 else 0.0
        diff = float(np.mean(sa) - np.mean(sb))
        z = diff / se if se > 0 else (0.0 if diff == 0 else float("inf"))
        rows.append({"variant": label, "gpu_mean": float(np.mean(sa)),
                     "cpu_mean": float(np.mean(sb)), "z": float(z)})
    return rows


def compare(dev: dict, cpu: dict) -> dict:
    """The agreement checks of ``dev`` (the GPU worker) against ``cpu``, with verdicts."""
    checks = {
        "start_states": max_rel(dev["starts"]["x0"], cpu["starts"]["x0"]),
        "prior_actions": max_rel(dev["starts"]["u_prior"], cpu["starts"]["u_prior"]),
        "first_prior_returns": max_rel(dev["starts"]["prior_return"],
                                       cpu["starts"]["prior_return"]),
        "all_prior_returns": max_rel(dev["grid"]["prior_return"], cpu["grid"]["prior_return"]),
    }
    tol = {"start_states": TOL_EXACT, "prior_actions": TOL_EXACT,
           "first_prior_returns": TOL_ROLLOUT, "all_prior_returns": TOL_ROLLOUT}
    stats = return_stats(dev["grid"], cpu["grid"])
    # the derivation of the start states is the learner's: its prior return of episode 0
    # must be the sweep's own (same platform), else first_starts has gone stale
    own = max_rel([r[0] for r in cpu["grid"]["prior_return"][0]], cpu["starts"]["prior_return"])
    return {"max_rel_diff": checks, "tolerance": tol,
            "agree": {k: v <= tol[k] for k, v in checks.items()},
            "returns": stats, "returns_agree": all(abs(r["z"]) <= Z_MAX for r in stats),
            "starts_match_the_sweep": own <= TOL_ROLLOUT}


def eta_seconds(paper: dict) -> float:
    """The whole paper study's time from its first chunks: set-up + compile + chunks."""
    per_chunk = paper["run_s"] * paper["chunk_episodes"] / paper["episodes"]
    n_chunks = -(-paper["study_episodes"] // paper["chunk_episodes"])
    return paper["setup_s"] + paper["compile_s"] + n_chunks * per_chunk


def _gb(n) -> str:
    return "n/a" if n is None else f"{n / 1e9:.3f} GB"


def report(dev: dict, cpu: dict, cmp: dict, *, dry_run: bool, command: str,
           machine: str, wall_s: float) -> str:
    """``gpu.md``."""
    g, c, p = dev["grid"], cpu["grid"], dev["paper"]
    lines = ["# GPU check (`benchmarks/speed/gpu_check.py`)", "",
             f"Command: `{command}`", f"Machine: {machine}",
             f"Total wall time: {wall_s:.0f} s.", ""]
    if dry_run:
        lines += ["**Dry run** (`--dry-run`): tiny configs, and the \"GPU\" column ran on the"
                  " CPU. The numbers mean nothing; the code path is the GPU's.", ""]
    ok = "yes" if all(cmp["agree"].values()) and cmp["returns_agree"] else "NO"
    lines += [f"## 1. Agreement: the first chunk of `{GRID_CONFIG}` on both, same seeds",
              "", f"Device `{g['device']}` against `{c['device']}`; {g['runs']} runs x"
              f" {g['episodes']} episodes. Agree: **{ok}**.", "",
              "| check | max relative difference | tolerance | agree |",
              "|---|---:|---:|---|"]
    for k, v in cmp["max_rel_diff"].items():
        lines.append(f"| {k.replace('_', ' ')} | {v:.2e} | {cmp['tolerance'][k]:.0e} |"
                     f" {'yes' if cmp['agree'][k] else 'NO'} |")
    lines += ["", "The start-state derivation reproduces the sweep's own prior return of"
              f" episode 0: {'yes' if cmp['starts_match_the_sweep'] else 'NO'}.", "",
              f"Learners' returns (mean over the chunk per seed, then over seeds; z = the"
              f" difference over its standard error, agree when |z| <= {Z_MAX:g}):", "",
              "| variant | GPU mean | CPU mean | z |", "|---|---:|---:|---:|"]
    lines += [f"| {r['variant']} | {r['gpu_mean']:.2f} | {r['cpu_mean']:.2f} | {r['z']:.2f} |"
              for r in cmp["returns"]]
    eta = eta_seconds(p)
    lines += ["", "## 2. Throughput (env steps/s, learning included, compile excluded)", "",
              "| study | device | runs | episodes timed | compile s | run s | env steps/s |",
              "|---|---|---:|---:|---:|---:|---:|"]
    for name, s in ((f"`{GRID_CONFIG}`", g), (f"`{GRID_CONFIG}`", c), (f"`{PAPER_CONFIG}`", p)):
        lines.append(f"| {name} | {s['device']} | {s['runs']} | {s['episodes']} |"
                     f" {s['compile_s']:.1f} | {s['run_s']:.1f} | {s['steps_per_s']:,.0f} |")
    lines += ["", f"## 3. ETA of the paper-scale study (`{PAPER_CONFIG}`, {p['runs']} runs x"
              f" {p['study_episodes']} episodes)", "",
              f"From its first {PAPER_CHUNKS} chunks of {p['chunk_episodes']} episodes:"
              f" set-up {p['setup_s']:.1f} s + compile {p['compile_s']:.1f} s +"
              f" {-(-p['study_episodes'] // p['chunk_episodes'])} chunks x"
              f" {p['run_s'] * p['chunk_episodes'] / p['episodes']:.2f} s ="
              f" **{eta / 60:.1f} minutes** on `{p['device']}`.", "",
              "## 4. Peak device memory against the sweep's estimate", "",
              f"Paper config on `{p['device']}`: peak in use {_gb(p['peak_bytes'])}, estimate"
              f" (`Plan.estimate_bytes`) {_gb(p['estimate_bytes'])}"
              + (f", ratio {p['peak_bytes'] / p['estimate_bytes']:.2f}."
                 if p["peak_bytes"] and p["estimate_bytes"] else
                 " (the CPU reports no device memory statistics).")]
    return "\n".join(lines) + "\n"


def has_gpu() -> bool:
    code = "import jax; print(any(d.platform == 'gpu' for d in jax.devices()))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    return r.stdout.strip().endswith("True")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dry-run", "--cpu", dest="dry_run", action="store_true",
                   help="tiny configs on the CPU only (no GPU needed; the numbers mean nothing)")
    p.add_argument("--out", type=Path, default=RESULTS, help="folder of gpu.md / gpu.json")
    p.add_argument("--timeout", type=float, default=600.0, help="seconds per platform")
    p.add_argument("--worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        from corerl_jax.runtime.hostdevices import configure_host_devices

        configure_host_devices([])  # as the CLI: one XLA device per core (CPU only)
        print(json.dumps(worker(args.worker.split(","), args.dry_run)))
        return 0
    if not args.dry_run and not has_gpu():
        print("error: no GPU visible to jax (pip install -e '.[cuda]'); --dry-run checks the"
              " script on the CPU", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    try:
        dev = run_worker("cpu" if args.dry_run else "", ["paper", "grid"], args.dry_run,
                         args.timeout)
        cpu = run_worker("cpu", ["grid"], args.dry_run, args.timeout)
    except (RuntimeError, subprocess.TimeoutExpired) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    wall = time.perf_counter() - t0
    cmp = compare(dev, cpu)
    from benchmarks.speed.benchlib import cpu_model

    machine = (f"{cpu_model()}, {os.cpu_count()} cores, device {dev['grid']['device']};"
               f" load average {load:.1f} at start")
    command = "python benchmarks/speed/gpu_check.py" + (" --dry-run" if args.dry_run else "")
    text = report(dev, cpu, cmp, dry_run=args.dry_run, command=command, machine=machine,
                  wall_s=wall)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "gpu.md").write_text(text)
    (args.out / "gpu.json").write_text(json.dumps(
        {"dry_run": args.dry_run, "compare": cmp, "eta_seconds": eta_seconds(dev["paper"]),
         "device": {k: v for k, v in dev.items() if k != "starts"}, "cpu": cpu}, indent=1))
    print(text, end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
