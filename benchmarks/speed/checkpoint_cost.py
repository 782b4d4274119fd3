"""What a late checkpoint of the paper's cartpole DDPG study costs: bytes and waiting.

    python benchmarks/speed/checkpoint_cost.py --json [--runs N] [--dir DIR] [--out DIR]
    python benchmarks/speed/checkpoint_cost.py --config tests/configs/tiny.yaml --runs 1  # seconds

The state of ``configs/cartpole_ddpg.yaml`` (400-300 networks, Adam states, target
networks, a 1e6-transition replay buffer per run) for N runs (default: scaled to this
machine's free memory, at most 42, the paper's grid), with every buffer FILLED with random
transitions (they compress poorly: a checkpoint late in a study). It saves three
checkpoints through the sweep's own checkpoint code and prints, as JSON:

- ``bytes_per_checkpoint``: the size of one checkpoint folder on disk;
- ``bytes_needed``: parameters + optimiser states + filled buffers (the whole learner
  state) + the per-episode metrics of a finished study;
- ``seconds_per_checkpoint``: wall seconds from the call until the checkpoint is on disk;
- ``wait_seconds``: the part of it the run waits for (all of it for a synchronous save);
- ``chunk_seconds``: one chunk (``chunk_episodes`` = 25) of the same runs, measured on one
  training episode (warm-up off, so every step trains) and scaled by 25;
- ``fraction_of_run_time``: waiting over run time at the config's default interval
  (``checkpoint_every`` chunks, or ``checkpoint_minutes`` where the sweep has it).

``--config`` measures another config's state the same way; ``--out DIR`` also writes the
measurements to ``DIR/checkpoint_cost.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.common import ROOT
from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])

import jax  # noqa: E402
import numpy as np  # noqa: E402

from corerl_jax import config as config_lib  # noqa: E402
from corerl_jax import sweep  # noqa: E402
from corerl_jax.learners import replay  # noqa: E402
from corerl_jax.runtime import checkpoint  # noqa: E402

CONFIG = ROOT / "configs" / "cartpole_ddpg.yaml"


def paper_config(runs: int, path: Path = CONFIG, **sweep_fields):
    """The paper config (or ``path``) with ``runs`` runs (one fixed-lambda variant x
    ``runs`` seeds)."""
    cfg = config_lib.load(path)
    s = dataclasses.replace(cfg.sweep, seeds=runs, lams=(0.0,), adaptive=False, **sweep_fields)
    return config_lib.validate(dataclasses.replace(cfg, sweep=s))


def default_runs(per_run_bytes: int) -> int:
    """As many runs as a 40th of the free memory holds (a shared machine), 1..42."""
    try:
        with open("/proc/meminfo") as f:
            avail = next(int(x.split()[1]) * 1024 for x in f if x.startswith("MemAvailable"))
    except (OSError, StopIteration):
        avail = 8 << 30
    return int(max(1, min(42, avail // 40 // per_run_bytes)))


def filled_state(cfg, rng: np.random.Generator):
    """The learner state of every run with its replay buffer full of random transitions."""
    env = sweep.make_env(cfg)
    agent = sweep.make_agent(cfg, env)
    from corerl_jax import grid as grid_lib

    vs = grid_lib.variants(cfg)
    hp = grid_lib.hparams(cfg, vs)
    idx = grid_lib.seed_indices(cfg, len(vs))
    init = jax.jit(jax.vmap(lambda i, h: agent.init(grid_lib.run_key(np.uint32(0), i), h)))
    state = init(idx, hp)

    def fill(x):
        if not isinstance(x, replay.ReplayBuffer):
            return x
        data = jax.tree.map(lambda a: rng.standard_normal(a.shape).astype(a.dtype), x.data)
        full = np.full(x.size.shape, x.data.reward.shape[1], np.int32)  # [G, capacity]
        return x.replace(data=data, ptr=np.zeros_like(full), size=full)

    state = jax.tree.map(fill, state, is_leaf=lambda x: isinstance(x, replay.ReplayBuffer))
    metrics = {k: np.zeros((int(idx.size), cfg.sweep.episodes, *agent.metric_shape(k)),
                           np.float32) for k in agent.metric_names}
    return jax.device_put(state), metrics, agent


def folder_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def measure_saves(out: Path, state, metrics, record, repeats: int = 3) -> dict:
    """Save ``repeats`` checkpoints with the sweep's checkpoint code: seconds and bytes."""
    total, wait = [], []
    if hasattr(checkpoint, "Checkpointer"):  # asynchronous writes
        ckpt = checkpoint.Checkpointer(out, keep=2)
        for step in range(1, repeats + 1):
            t0 = time.perf_counter()
            ckpt.submit(step, ckpt.host_copy(state), metrics, record)
            wait.append(time.perf_counter() - t0)
            ckpt.wait()
            total.append(time.perf_counter() - t0)
        step_dir = ckpt.root / str(repeats)
    else:  # synchronous orbax saves
        for step in range(1, repeats + 1):
            t0 = time.perf_counter()
            checkpoint.save(out, step, jax.device_get(state), metrics, record, 2)
            total.append(time.perf_counter() - t0)
        wait = total
        step_dir = out / checkpoint.DIRNAME / str(repeats)
    return {"bytes_per_checkpoint": folder_bytes(step_dir),
            "seconds_per_checkpoint": float(np.median(total)),
            "wait_seconds": float(np.median(wait))}


def chunk_seconds(runs: int, path: Path = CONFIG) -> float:
    """Seconds of one 25-episode chunk of ``runs`` paper-config runs (one episode x 25)."""
    cfg = paper_config(runs, path, episodes=2, chunk_episodes=1)
    # the warm-up is the shared mixing section's (every learner's), not the learner's own
    cfg = config_lib.validate(dataclasses.replace(
        cfg, mixing=cfg.mixing.replace(warmup_episodes=0)))
    out = sweep.run(cfg, progress=False, log=lambda *_: None)
    return out.run_seconds / 2 * 25


def fraction(cfg, save: dict, chunk: float) -> tuple[float, float]:
    """(waiting over run time, seconds between checkpoints) at the default interval."""
    every = cfg.sweep.checkpoint_every
    minutes = getattr(cfg.sweep, "checkpoint_minutes", 0.0)
    chunks = [k for k in (every, math.ceil(minutes * 60 / chunk) if minutes else 0) if k]
    interval = min(chunks) * chunk if chunks else math.inf
    # an asynchronous write longer than the interval makes the next checkpoint wait
    wait = save["wait_seconds"] + max(0.0, save["seconds_per_checkpoint"] - interval)
    return wait / (interval + wait), interval


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--json", action="store_true", help="print the measurements as JSON")
    p.add_argument("--runs", type=int, help="runs (default: scaled to the free memory)")
    p.add_argument("--dir", type=Path, help="where to write the checkpoints (default: a"
                   " temporary folder, removed)")
    p.add_argument("--config", type=Path, default=CONFIG,
                   help="the config whose state is measured (default: the paper's)")
    p.add_argument("--out", type=Path, help="also write checkpoint_cost.json here")
    args = p.parse_args(argv)
    rng = np.random.default_rng(0)
    cfg1 = paper_config(1, args.config)
    agent1 = sweep.make_agent(cfg1, sweep.make_env(cfg1))
    per_run = sweep.make_plan(cfg1, agent1).state_bytes_per_run
    runs = args.runs or default_runs(per_run)
    cfg = paper_config(runs, args.config)
    state, metrics, _ = filled_state(cfg, rng)
    needed = sum(x.nbytes for x in jax.tree.leaves(state)) + sum(
        m.nbytes for m in metrics.values())
    record = {"config": config_lib.to_dict(cfg)}
    work = Path(tempfile.mkdtemp(prefix="ckpt-cost-", dir=args.dir))
    try:
        save = measure_saves(work, state, metrics, record)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    del state
    chunk = chunk_seconds(runs, args.config)
    frac, interval = fraction(cfg, save, chunk)
    result = {
        "config": str(args.config), "runs": runs, "buffer_size": cfg.ddpg.buffer_size,
        "hidden": list(cfg.ddpg.hidden),
        "bytes_needed": int(needed), **save, "bytes_ratio": save["bytes_per_checkpoint"] / needed,
        "chunk_seconds": chunk, "checkpoint_interval_seconds": interval,
        "fraction_of_run_time": frac,
        "devices": f"{jax.devices()[0].platform} x {len(jax.devices())}",
        "load_average_1min": os.getloadavg()[0],
    }
    print(json.dumps(result, indent=2) if args.json else
          "\n".join(f"{k}: {v}" for k, v in result.items()))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "checkpoint_cost.json").write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
