"""Sweep throughput: (a) host devices 1 vs one per core, (b) replay capacity 1e4..1e6.

    python benchmarks/speed/sweep_scaling.py [--episodes 40] [--out benchmarks/results]

(a) runs ``python -m corerl_jax.sweep configs/cartpole_ddpg_cpu.yaml`` in subprocesses
with ``--host-devices 1`` and ``--host-devices N`` (N = cores), alternating, and reads
``meta.json``: the ratio justifies the default. (b) times one compiled chunk of the same
grid at three buffer capacities in one process: if a buffer write copied the buffer,
throughput would fall ~100x from 1e4 to 1e6. Compile time is reported apart. Writes
``sweep_scaling.json`` and ``sweep_scaling.md``. ``--smoke``: the tests' tiny config, one
small capacity and two episodes (seconds, to check the script; the numbers mean nothing).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.common import RESULTS, ROOT

CONFIG = ROOT / "configs" / "cartpole_ddpg_cpu.yaml"
SMOKE_CONFIG = ROOT / "tests" / "configs" / "tiny.yaml"


def host_device_runs(episodes: int, repeats: int, config: Path = CONFIG) -> list[dict]:
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    rows = []
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    for rep in range(repeats):
        for n in sorted({1, cores}):
            with tempfile.TemporaryDirectory() as out:
                cmd = [sys.executable, "-m", "corerl_jax.sweep", str(config), "--episodes",
                       str(episodes), "--host-devices", str(n), "--out", out, "--no-figures",
                       "--no-progress"]
                subprocess.run(cmd, cwd=ROOT, env=env, check=True, capture_output=True)
                meta = json.loads((Path(out) / "meta.json").read_text())
            rows.append({"host_devices": n, "repeat": rep,
                         "env_steps_per_second": meta["env_steps_per_second"],
                         "compile_seconds": meta["compile_seconds"],
                         "run_seconds": meta["run_seconds"]})
            print(rows[-1], flush=True)
    return rows


def capacity_runs(capacities: list[int], n_runs: int, episodes: int,
                  config: Path = CONFIG) -> list[dict]:
    import jax
    import numpy as np

    from corerl_jax import config as config_lib
    from corerl_jax import grid as grid_lib
    from corerl_jax import sweep as sweep_lib

    base = config_lib.load(config)
    rows = []
    for cap in capacities:
        cfg = dataclasses.replace(base, ddpg=dataclasses.replace(base.ddpg, buffer_size=cap))
        env = sweep_lib.make_env(cfg)
        agent = sweep_lib.make_agent(cfg, env)
        prior = sweep_lib.make_prior(cfg, env)
        vs = grid_lib.variants(cfg)
        hp = jax.tree.map(lambda x: x[:n_runs], grid_lib.hparams(cfg, vs))
        seeds = np.arange(n_runs, dtype=np.int32)
        prog = sweep_lib.compile_sweep(agent, 1)
        state = prog.init(np.uint32(0), seeds, hp)
        eps = np.arange(episodes, dtype=np.int32)
        t0 = time.perf_counter()
        data = prog.env_data  # the env's data fields (none for the cartpole)
        chunk = prog.chunk.lower(state, hp, prior, eps, np.int32(10 * episodes), data).compile()
        compile_s = time.perf_counter() - t0
        # warm-up, fills the buffers
        state, m = chunk(state, hp, prior, eps, np.int32(10 * episodes), data)
        jax.block_until_ready(m)
        t0 = time.perf_counter()
        state, m = chunk(state, hp, prior, eps + episodes, np.int32(10 * episodes), data)
        jax.block_until_ready(m)
        run_s = time.perf_counter() - t0
        steps = n_runs * episodes * env.episode_steps
        rows.append({"buffer_size": cap, "runs": n_runs, "compile_seconds": compile_s,
                     "run_seconds": run_s, "env_steps_per_second": steps / run_s})
        print(rows[-1], flush=True)
    return rows


def markdown(res: dict) -> str:
    lines = ["# Sweep scaling", "", f"Machine: {res['machine']}", ""]
    hd = res["host_devices"]
    if hd:
        lines += [f"## Host devices (CPU config, `--episodes {res['episodes']}`)", "",
                  "| host devices | env steps/s (median) | compile s | ratio vs 1 |",
                  "|---:|---:|---:|---:|"]
        import statistics

        by_n: dict[int, list[dict]] = {}
        for r in hd:
            by_n.setdefault(r["host_devices"], []).append(r)
        base = statistics.median(r["env_steps_per_second"] for r in by_n[1])
        for n, rs in sorted(by_n.items()):
            med = statistics.median(r["env_steps_per_second"] for r in rs)
            comp = statistics.median(r["compile_seconds"] for r in rs)
            lines.append(f"| {n} | {med:,.0f} | {comp:.1f} | {med / base:.2f} |")
        lines.append("")
    cap = res["capacity"]
    if cap:
        lines += ["## Replay capacity (one device, one chunk after warm-up)", "",
                  "| buffer size | runs | env steps/s | compile s | ratio vs smallest |",
                  "|---:|---:|---:|---:|---:|"]
        base = cap[0]["env_steps_per_second"]
        for r in cap:
            sps = r["env_steps_per_second"]
            lines.append(f"| {r['buffer_size']:,} | {r['runs']} | {sps:,.0f}"
                         f" | {r['compile_seconds']:.1f} | {sps / base:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--episodes", type=int, default=40)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--out", type=Path, default=RESULTS)
    p.add_argument("--skip-host-devices", action="store_true")
    p.add_argument("--smoke", action="store_true", help="tiny sizes: checks the script")
    args = p.parse_args(argv)
    config, capacities, n_runs, episodes = (
        (SMOKE_CONFIG, [1_000], 2, 2) if args.smoke
        else (CONFIG, [10_000, 100_000, 1_000_000], 7, 5))
    if args.smoke:
        args.episodes, args.repeats = min(args.episodes, 2), 1
    res = {
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "config": str(config.relative_to(ROOT)),
        "episodes": args.episodes,
        "host_devices": [] if args.skip_host_devices else host_device_runs(
            args.episodes, args.repeats, config),
        "capacity": capacity_runs(capacities, n_runs=n_runs, episodes=episodes, config=config),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "sweep_scaling.json").write_text(json.dumps(res, indent=2))
    (args.out / "sweep_scaling.md").write_text(markdown(res))
    print(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
