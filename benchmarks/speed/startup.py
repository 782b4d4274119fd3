"""Start-up: ``python -m corerl_jax.sweep --help`` against ``python -c "import jax"``.

    python benchmarks/speed/startup.py [--rounds 7] [--out benchmarks/results]

Each round runs both commands once in fresh processes, the order flipped every round (a
shared machine drifts; side by side, rounds alternated), and the median of the per-round
ratios is reported with its spread. The goal: the CLI's help costs at most 1.5x the jax
import (it imports jax, never brax or MuJoCo). It also times a config error
(``sweep.seeds: 0``), which imports the named env's module and nothing of brax.

``--live`` instead measures the live outputs' host cost per chunk
(:mod:`corerl_jax.sweep.live`) for a config's grid, on stand-in metrics: formatting a
chunk's rows and rewriting results.csv with every row so far.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.common import ROOT

COMMANDS = {
    "import_jax": [sys.executable, "-c", "import jax"],
    "sweep_help": [sys.executable, "-m", "corerl_jax.sweep", "--help"],
}


def _seconds(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
    return time.perf_counter() - t


def startup(rounds: int) -> dict:
    """Per-round seconds of each command and the median ratio help / import jax."""
    bad = Path(tempfile.mkdtemp()) / "bad.yaml"
    bad.write_text("algo: ddpg\nenv: {name: cartpole}\nsweep: {seeds: 0}\n")
    cmds = {**COMMANDS, "config_error": [sys.executable, "-m", "corerl_jax.sweep", str(bad)]}
    times: dict[str, list[float]] = {k: [] for k in cmds}
    for r in range(rounds):
        for name in (list(cmds) if r % 2 == 0 else list(cmds)[::-1]):
            if name == "config_error":
                t = time.perf_counter()
                subprocess.run(cmds[name], cwd=ROOT, capture_output=True, check=False)
                times[name].append(time.perf_counter() - t)
            else:
                times[name].append(_seconds(cmds[name]))
    ratios = [h / j for h, j in zip(times["sweep_help"], times["import_jax"], strict=True)]
    return {"rounds": rounds, "seconds": times,
            "median_seconds": {k: statistics.median(v) for k, v in times.items()},
            "help_over_import_jax": {"median": statistics.median(ratios),
                                     "min": min(ratios), "max": max(ratios)}}


def live_cost(config: str, chunks: int) -> dict:
    """Host seconds per chunk of the live outputs for ``config``'s grid (stand-in data)."""
    import dataclasses
    import math
    import types

    import numpy as np

    from corerl_jax import config as config_lib
    from corerl_jax import grid as grid_lib
    from corerl_jax.sweep import live

    cfg = config_lib.load(config)
    vs, s = grid_lib.variants(cfg), cfg.sweep
    n_runs, chunk = len(vs) * s.seeds * len(grid_lib.axis_points(cfg)), s.chunk_episodes
    n_chunks = min(chunks, math.ceil(s.episodes / chunk))
    cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(s, episodes=n_chunks * chunk))
    names = ("episode_return", "prior_return", "improvement", "lam_mean", "td_abs_mean",
             "lam_sat_frac", "eval_return", "critic_loss", "q_mean", "diverged",
             "max_abs_theta", "max_abs_x")
    agent = types.SimpleNamespace(metric_names=names)
    plan = types.SimpleNamespace(points=grid_lib.axis_points(cfg), variants=vs, n_runs=n_runs)
    sw = types.SimpleNamespace(cfg=cfg, plan=plan, agent=agent, chunk=chunk, n_chunks=n_chunks,
                               env=types.SimpleNamespace(episode_steps=1000))
    rng = np.random.default_rng(0)
    gathered = {k: rng.normal(size=(n_runs, n_chunks * chunk)).astype(np.float32)
                for k in names}
    gathered["diverged"][:] = 0
    out_dir = Path(tempfile.mkdtemp())
    out = live.LiveOutputs(sw, out_dir, gathered, start=0)
    per_chunk, writes = [], []
    for c in range(n_chunks):
        out.next_write = 0.0  # time every rewrite (the budget would skip some)
        t = time.perf_counter()
        out.chunk_done(c, gathered)
        per_chunk.append(time.perf_counter() - t)
        writes.append(out.write_seconds)
    return {"config": config, "runs": n_runs, "chunk_episodes": chunk, "chunks": n_chunks,
            "rows_at_end": n_runs * n_chunks * chunk,
            "chunk_done_seconds": {"median": statistics.median(per_chunk),
                                   "last": per_chunk[-1]},
            "results_rewrite_seconds": {"median": statistics.median(writes),
                                        "last": writes[-1]}}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=7)
    p.add_argument("--live", metavar="CONFIG", help="measure the live outputs' cost instead")
    p.add_argument("--chunks", type=int, default=20, help="--live: chunks to time")
    p.add_argument("--out", type=Path, help="also write startup.json / live_outputs.json here")
    args = p.parse_args(argv)
    result = live_cost(args.live, args.chunks) if args.live else startup(args.rounds)
    result["loadavg"] = Path("/proc/loadavg").read_text().split()[:3] if Path(
        "/proc/loadavg").exists() else None
    text = json.dumps(result, indent=2)
    print(text)
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / ("live_outputs.json" if args.live else "startup.json")).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
