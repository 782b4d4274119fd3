"""Run a whole seeds x lambda study as ONE compiled program: ``python -m corerl_jax.sweep``.

    python -m corerl_jax.sweep configs/cartpole_ddpg_cpu.yaml --out runs/cartpole

The grid (fixed-lambda variants, the adaptive variant, seeds) is flattened to one axis,
vmapped, and split over all local devices with ``jax.sharding``; on a CPU the host is
split into one XLA device per core (one XLA:CPU program uses about one core however
wide the vmap). Training runs in chunks of episodes; between chunks the host shows
progress. Outputs in ``--out``: ``results.csv``, ``summary.csv`` (bootstrap intervals per
cell, also printed as a table with a lambda recommendation), ``config.json``,
``meta.json``, ``improvement.png`` and ``lambda_tradeoff.png``.

With ``--distributed`` several processes (on one or many machines) run the same grid
through JAX's multi-process runtime (``jax.distributed.initialize``): the mesh spans the
devices of every process, each process computes and writes its own rows
(``--out/shards/``), and process 0 merges them into the outputs above (docs/scale.md).
"""

from __future__ import annotations

import sys

from corerl_jax.hostdevices import configure_host_devices

if __name__ == "__main__":
    configure_host_devices(sys.argv[1:])
    # XLA's C++ log (before jax loads it): loading cached programs logs two harmless lines
    # per program ("Assume version compatibility", "+prefer-no-gather ... SIGILL"), some
    # 300 lines on a warm start. Errors still reach Python as exceptions; to see the log,
    # set TF_CPP_MIN_LOG_LEVEL=0.
    import os

    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


import argparse
import concurrent.futures
import copy
import dataclasses
import json
import math
import os
import platform
import signal
import subprocess
import time
import warnings
from pathlib import Path

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

import envs_jax
from corerl_jax import compile_cache as compile_cache_lib
from corerl_jax import config as config_lib
from corerl_jax import cpu_lowering, program_cache
from corerl_jax import grid as grid_lib
from corerl_jax.config import Config, ConfigError


# --- building blocks ------------------------------------------------------------------
def make_env(cfg: Config) -> envs_jax.PureEnv:
    """The env of ``cfg.env`` (a registered name or ``module:Class``), checked.

    A bad name, path, class or parameter is a ConfigError (``corerl_jax.extend``).
    """
    from corerl_jax import extend

    return extend.make_env(cfg.env.name, cfg.env.params)


def make_prior(cfg: Config, env: envs_jax.PureEnv):
    """The control prior of ``cfg.prior``: the factory the env's registry entry names.

    ``prior.kind`` is one of ``envs_jax.prior_kinds(env name)`` or ``module:factory``;
    errors are ConfigErrors before compiling (``corerl_jax.extend.make_prior``).
    """
    from corerl_jax import extend

    return extend.make_prior(cfg.env.name, env, cfg.prior.kind, cfg.prior.options)


def make_priors(cfg: Config, env: envs_jax.PureEnv, points: list) -> list | None:
    """One prior per axis point when ``sweep.axes`` has ``prior.*`` keys, else None.

    Each is ``make_prior`` with the point's values in ``prior.options`` (one synthesis per
    distinct value set). A value that cannot be built, or priors whose pytrees differ in
    structure or shapes, is a ConfigError naming the key and value, before compiling.
    """
    keys = grid_lib.prior_keys(cfg)
    if not keys:
        return None
    from corerl_jax import extend

    built: dict[tuple, object] = {}
    out = []
    for point in points:
        values = tuple((k, point[k]) for k in keys)
        if values not in built:
            options = {**cfg.prior.options, **{k.partition(".")[2]: v for k, v in values}}
            try:
                built[values] = extend.make_prior(cfg.env.name, env, cfg.prior.kind, options)
            except ConfigError as e:
                where = ", ".join(f"{k}={v:g}" for k, v in values)
                raise ConfigError(f"sweep.axes: the prior at {where} cannot be built: {e}"
                                  ) from None
        out.append(built[values])
    shapes = [jax.tree.map(np.shape, p) for p in out]
    for p, shape in zip(points, shapes, strict=True):
        if shape != shapes[0]:
            raise ConfigError(f"sweep.axes: the prior at {grid_lib.point_label(p)} has another"
                              f" structure than at {grid_lib.point_label(points[0])}")
    return out


def make_agent(cfg: Config, env: envs_jax.PureEnv):
    """The learner of ``cfg.algo``, built on its struct (``cfg.learner``)."""
    from corerl_jax.learners import LEARNERS

    return LEARNERS[cfg.algo](env, cfg.learner, eval_every=cfg.sweep.eval_every)


@dataclasses.dataclass(frozen=True)
class Plan:
    """What will run, computed before anything is compiled."""

    variants: list
    n_runs: int  # axis points x variants x seeds
    n_devices: int
    n_padded: int  # runs after padding to a multiple of n_devices
    state_bytes_per_run: int
    buffer_bytes_per_run: int
    available_bytes: int | None

    n_local_devices: int = 0  # devices of this process in the mesh (0: all of them)
    # per-run arrays that live only inside the chunk (an on-policy rollout batch); the
    # replay buffer of DDPG is part of the state and counted in state_bytes_per_run
    transient_bytes_per_run: int = 0
    points: list = dataclasses.field(default_factory=lambda: [{}])  # grid.axis_points

    @property
    def n_local_runs(self) -> int:
        """Runs held by this process (all of them unless ``--distributed``)."""
        local = self.n_local_devices or self.n_devices
        return self.n_padded * local // self.n_devices

    @property
    def estimate_bytes(self) -> int:
        """Bytes this process needs: 1.25 x its runs' training states plus transient arrays."""
        # Memory of this process. The chunk donates its input state; allow 25% for
        # temporaries and outputs.
        per_run = self.state_bytes_per_run + self.transient_bytes_per_run
        return int(1.25 * self.n_local_runs * per_run)


def available_memory_bytes(device) -> int | None:
    """Free memory of the device (host RAM for CPU devices), None if unknown."""
    if device.platform == "cpu":
        try:
            with open("/proc/meminfo") as f:
                for line in f:
                    if line.startswith("MemAvailable:"):
                        return int(line.split()[1]) * 1024
        except OSError:
            return None
        return None
    try:
        stats = device.memory_stats() or {}
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    except (KeyError, TypeError, AttributeError):
        return None


def make_plan(cfg: Config, agent) -> Plan:
    """The :class:`Plan` of ``cfg``, sized before anything is compiled or run.

    Runs padded to a multiple of the devices used, per-run state bytes from
    ``jax.eval_shape(agent.init)``, buffer bytes and the free memory of a local device.
    """
    vs = grid_lib.variants(cfg)
    n_runs = grid_lib.n_cells(cfg, vs) * cfg.sweep.seeds
    # several processes: every device takes part (padded runs fill the spare ones)
    n_devices = len(jax.devices()) if jax.process_count() > 1 else min(len(jax.devices()),
                                                                        n_runs)
    n_padded = math.ceil(n_runs / n_devices) * n_devices
    hp1 = jax.tree.map(lambda x: x[0], grid_lib.hparams(cfg, vs[:1]))
    key = jax.ShapeDtypeStruct((2,), np.uint32)  # abstract: nothing runs or compiles
    shapes = jax.eval_shape(agent.init, key, hp1)
    state_bytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes))
    buffer_bytes = agent.buffer_bytes()
    transient = 0 if agent.buffer_in_state else buffer_bytes
    return Plan(vs, n_runs, n_devices, n_padded, state_bytes, buffer_bytes,
                available_memory_bytes(jax.local_devices()[0]), jax.local_device_count(),
                transient_bytes_per_run=transient, points=grid_lib.axis_points(cfg))


def _gb(n: float) -> str:
    return f"{n / 1e9:.2f} GB"


def describe(plan: Plan, cfg: Config) -> str:
    """Two log lines before compiling: the grid (variants x seeds, devices) and the memory."""
    dev = jax.devices()[0]
    avail = "unknown" if plan.available_bytes is None else _gb(plan.available_bytes)
    axes = "".join(f"{len(v)} {k} ({', '.join(f'{x:g}' for x in v)}) x "
                   for k, v in cfg.sweep.axes.items())
    return (
        f"grid: {axes}{len(plan.variants)} variants x {cfg.sweep.seeds} seeds ="
        f" {plan.n_runs} runs"
        f" ({', '.join(v.label for v in plan.variants)}), {cfg.sweep.episodes} episodes each,"
        f" on {plan.n_devices} {dev.platform} device(s)"
        + (f" of {jax.process_count()} processes" if jax.process_count() > 1 else "")
        + (f" (padded to {plan.n_padded})" if plan.n_padded != plan.n_runs else "")
        + f"\nmemory estimate: {_gb(plan.estimate_bytes)} (replay/rollout buffers"
        f" {_gb(plan.n_local_runs * plan.buffer_bytes_per_run)}); available {avail}"
    )


def check_memory(plan: Plan) -> None:
    """Raise ``MemoryError`` (saying what to lower) above 90% of the available memory.

    Passes when the available memory is unknown.
    """
    if plan.available_bytes is not None and plan.estimate_bytes > 0.9 * plan.available_bytes:
        raise MemoryError(
            f"the sweep needs about {_gb(plan.estimate_bytes)} but only"
            f" {_gb(plan.available_bytes)} is available: lower ddpg.buffer_size (or"
            f" n_envs of an on-policy learner; now {_gb(plan.buffer_bytes_per_run)} of buffers"
            " per run) or run fewer seeds/variants"
        )


# --- the compiled program ----------------------------------------------------------------
@dataclasses.dataclass
class Compiled:
    """The sweep's two jitted programs, with the grid axis ``G`` split over devices.

    ``init(base_seed [], seed_idx [G], hp [G]) -> state [G, ...]`` and
    ``chunk(state, hp, prior, episodes [C], n_episodes [], env_data) -> (state, metrics
    [G, C, ...])`` (the state is donated); ``env_data`` is the env's data fields
    (``PureEnv.data()``, host arrays to pass replicated, usually empty). ``sharding``
    splits ``G``, ``replicated`` copies to every device.
    """

    init: object  # jitted vmapped init
    chunk: object  # jitted vmapped run_chunk
    sharding: NamedSharding
    replicated: NamedSharding
    env_data: dict


def with_env_data(agent, data: dict):
    """``agent`` on a copy of its env whose data fields are ``data`` (a program's inputs)."""
    if not data:
        return agent
    out = copy.copy(agent)
    out.env = agent.env.with_data(data)
    return out


def compile_sweep(agent, n_devices: int, prior_per_run: bool = False) -> Compiled:
    """Jitted ``vmap(init)`` and ``vmap(run_chunk)`` with the grid axis over devices.

    With ``prior_per_run`` (a ``prior.*`` axis) the prior is a stacked ``[G, ...]`` pytree,
    vmapped and split like the hyperparameters; otherwise one prior shared by all runs.
    """
    # A plain (auto-sharded) mesh: the runs are independent, XLA needs no collectives.
    mesh = Mesh(np.asarray(jax.devices()[:n_devices]), ("grid",))
    sharding = NamedSharding(mesh, P("grid"))
    replicated = NamedSharding(mesh, P())
    def init_run(base_seed, seed_index, hp):
        return agent.init(grid_lib.run_key(base_seed, seed_index), hp)

    def run_chunk(ts, hp, prior, episodes, n_episodes, env_data):
        return with_env_data(agent, env_data).run_chunk(ts, hp, prior, episodes, n_episodes)

    init = jax.jit(jax.vmap(init_run, in_axes=(None, 0, 0)), in_shardings=(replicated, sharding,
                   sharding), out_shardings=sharding)
    chunk = jax.jit(
        jax.vmap(run_chunk, in_axes=(0, 0, 0 if prior_per_run else None, None, None, None)),
        donate_argnums=0,
        out_shardings=(sharding, sharding),
    )
    return Compiled(init, chunk, sharding, replicated, agent.env.data())


def compile_programs(prog: Compiled, init_args: tuple, chunk_args, *, context, folder,
                     log=print):
    """The initial state (init compiled and run) and the chunk program (program cache).

    ``chunk_args(state)`` is the chunk's arguments for a state. The init program is compiled
    as usual (a second or two): loaded from the program cache, the on-policy learners' init
    crashed XLA:CPU (jax 0.9.2), their chunk did not. It compiles and runs on a second thread
    while this one traces and lowers the chunk against the state's shapes and shardings
    (Python, one core), so the two overlap; the programs are the ones a sequential start
    builds, so results are identical. (Compiling init while the chunk compiles gains
    nothing on 2 cores: XLA's compile of the chunk already keeps about 1.6 of them busy.)
    Both are lowered with :func:`corerl_jax.cpu_lowering.unrolled_threefry`.
    """
    with cpu_lowering.unrolled_threefry(), concurrent.futures.ThreadPoolExecutor(1) as pool:
        init_lowered = prog.init.lower(*init_args)
        init_done = pool.submit(lambda: init_lowered.compile()(*init_args))
        try:
            compiled = program_cache.compile_program(
                prog.chunk, chunk_args(init_lowered.out_info), name="chunk", context=context,
                folder=folder, devices=prog.sharding.mesh.devices.flat, log=log)
        finally:
            state = init_done.result()
    return state, compiled


def to_devices(tree, sharding: NamedSharding):
    """Host (NumPy) leaves as global arrays; each process places only its own part.

    The same on one process as ``jax.device_put``; with several processes every one
    holds the whole host value (it is built from the config) and contributes its shards.
    """
    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree.map(put, tree)


def copy_local_rows(metrics: dict, gathered: dict, columns: slice) -> None:
    """Copy the grid rows this process holds of a chunk's ``metrics`` into ``gathered``."""
    for name, value in metrics.items():
        for shard in value.addressable_shards:
            gathered[name][shard.index[0], columns] = np.asarray(shard.data)


def local_rows(sharding: NamedSharding, n_padded: int) -> np.ndarray:
    """Indices of the grid rows held by this process's devices (sorted)."""
    index = sharding.addressable_devices_indices_map((n_padded,))
    return np.unique(np.concatenate([np.arange(n_padded)[i] for i in index.values()]))


def merge_shards(out_dir: Path, gathered: dict, n_processes: int) -> None:
    """Process 0: fill ``gathered`` from every process's ``shards/process-<i>.npz``."""
    for i in range(n_processes):
        with np.load(out_dir / SHARD_DIR / f"process-{i}.npz") as shard:
            rows = shard["rows"]
            for name in gathered:
                gathered[name][rows] = shard[name]


@dataclasses.dataclass
class SweepOutput:
    """What :func:`run` returns: the per-episode metrics of the whole grid and its costs.

    ``metrics`` are ``[K * V, S, E]`` (``probe_u_mix [K * V, S, E, P, A]``), cell ``k * V + v``
    being variant ``v`` at axis point ``points[k]``; ``[V, S, E]`` without axes (``K = 1``).
    ``env_steps`` counts ``episode_steps`` per episode run.
    """

    cfg: Config
    variants: list
    metrics: dict  # name -> np.ndarray [V, S, E]
    compile_seconds: float
    run_seconds: float
    env_steps: int
    n_devices: int
    probe_states: np.ndarray  # [P, physical_state_size]; probe_u_mix is taken at their obs
    points: list = dataclasses.field(default_factory=lambda: [{}])  # axis points (grid.py)
    programs: str = "traced"  # "loaded": the chunk program came from the program cache
    # before compiling: env, prior synthesis, learner (its probe states), plan, transfers
    setup_seconds: float = 0.0


def _progress_postfix(metrics: dict, variants: list, seeds: int,
                      points: list | None = None) -> str:
    """Per-variant mean +- std across seeds of the chunk's mean improvement.

    With axes, grouped per axis point (``actor_lr=0.001: λ0 ... | ad ...; ...``).
    """
    imp = np.where(metrics["diverged"] > 0, np.nan, metrics["improvement"])  # [G, C]
    groups = []
    for k, point in enumerate(points or [{}]):
        parts = []
        for v_idx, v in enumerate(variants):
            cell = k * len(variants) + v_idx
            with np.errstate(all="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN: every seed diverged
                per_seed = np.nanmean(imp[cell * seeds : (cell + 1) * seeds], axis=1)
                per_seed = per_seed[np.isfinite(per_seed)]
            name = "ad" if v.lam_mode == "adaptive" else f"λ{v.lam:g}"
            parts.append(f"{name} {np.mean(per_seed):+.0f}±{np.std(per_seed):.0f}"
                         if per_seed.size else f"{name} diverged")
        head = ", ".join(f"{key.partition('.')[2]}={x:g}" for key, x in point.items())
        groups.append((f"{head}: " if head else "") + " | ".join(parts))
    return "; ".join(groups)


SHARD_DIR = "shards"  # per-process results of a --distributed sweep


class SweepInterruptedError(RuntimeError):
    """The sweep stopped at a chunk boundary after SIGINT (checkpointed if enabled)."""


def checkpoint_record(cfg: Config, plan: Plan) -> dict:
    """What must match for a checkpoint to be resumed (the device split fixes shapes)."""
    c = config_lib.to_dict(cfg)
    c["sweep"].pop("host_devices")  # compared through n_devices below
    return {"config": c, "n_devices": plan.n_devices, "n_padded": plan.n_padded}


def run(cfg: Config, *, progress: bool = True, log=print, out_dir: Path | None = None,
        resume: bool = False, stop_requested=lambda: False,
        compile_cache: bool = True, overwrite: bool = False) -> SweepOutput | None:
    """Run the sweep of ``cfg``; returns per-episode metrics shaped ``[V, S, E]``.

    With ``overwrite`` the checkpoints already in ``out_dir`` are removed, but only once
    the env (its data), the prior and the plan have been built: a bad config or data file
    loses nothing already written.

    With ``compile_cache`` (default) XLA's persistent compilation cache is on
    (:mod:`corerl_jax.compile_cache`), and so is the program cache beside it
    (:mod:`corerl_jax.program_cache`): a second run of the same config loads its traced
    and compiled programs instead of tracing and compiling them, with identical results.

    With ``out_dir`` a checkpoint is saved there every ``sweep.checkpoint_every`` chunks
    (and when ``stop_requested()`` turns true, after which :class:`SweepInterruptedError` is
    raised); ``resume`` continues from the newest checkpoint, with identical results.

    Under ``jax.distributed`` (several processes) each process writes its rows to
    ``out_dir/shards/process-<i>.npz``; process 0 merges them and returns the output,
    the others return None. No checkpoints are taken there and resume is refused.
    """
    from tqdm import tqdm

    from corerl_jax import checkpoint

    n_processes = jax.process_count()
    if n_processes > 1 and (resume or out_dir is None):
        raise ConfigError("--distributed: needs --out (a directory every process can write)"
                          " and does not support --resume (no checkpoints are taken)")
    t_setup = time.perf_counter()
    cfg = config_lib.validate(cfg)  # a config built with dataclasses.replace is checked too
    cache_dir = compile_cache_lib.enable() if compile_cache else None
    env = make_env(cfg)
    prior = make_prior(cfg, env)
    priors = make_priors(cfg, env, grid_lib.axis_points(cfg))  # a prior.* axis: one per point
    agent = make_agent(cfg, env)
    plan = make_plan(cfg, agent)
    log(describe(plan, cfg))
    check_memory(plan)
    record = checkpoint_record(cfg, plan)
    if resume:  # refuse a mismatched checkpoint before compiling anything
        resume_step = checkpoint.check_resumable(out_dir, record)
    if overwrite and out_dir is not None and jax.process_index() == 0:
        import shutil

        for name in (checkpoint.DIRNAME, SHARD_DIR):
            shutil.rmtree(out_dir / name, ignore_errors=True)

    vs = plan.variants
    if priors is not None:
        prior = grid_lib.pad(grid_lib.per_run(priors, len(vs), cfg.sweep.seeds), plan.n_padded)
    # Everything is built on the host and transferred: only init and the chunk compile.
    hp = grid_lib.pad(grid_lib.hparams(cfg, vs), plan.n_padded)
    seed_idx = grid_lib.pad(grid_lib.seed_indices(cfg, len(plan.points) * len(vs)),
                            plan.n_padded)
    prog = compile_sweep(agent, plan.n_devices, prior_per_run=priors is not None)
    hp = to_devices(hp, prog.sharding)
    seed_idx = to_devices(seed_idx, prog.sharding)
    prior = to_devices(prior, prog.replicated if priors is None else prog.sharding)
    shared = lambda x: to_devices(x, prog.replicated)  # noqa: E731  (same on every device)
    env_data = shared(prog.env_data)

    n_ep, chunk = cfg.sweep.episodes, min(cfg.sweep.chunk_episodes, cfg.sweep.episodes)
    n_chunks = math.ceil(n_ep / chunk)
    t0 = time.perf_counter()
    setup_seconds = t0 - t_setup
    n_ep_arg = shared(np.int32(n_ep))
    episodes0 = shared(np.arange(chunk, dtype=np.int32))
    state, compiled = compile_programs(
        prog, (shared(np.uint32(cfg.sweep.seed)), seed_idx, hp),
        lambda state: (state, hp, prior, episodes0, n_ep_arg, env_data),
        context=(cfg, agent), folder=compile_cache_lib.programs_dir(cache_dir), log=log)
    compile_seconds = time.perf_counter() - t0
    # Host copy of every per-episode metric, [G_pad, n_chunks * chunk], NaN until run.
    gathered = {k: np.full((plan.n_padded, n_chunks * chunk, *agent.metric_shape(k)), np.nan,
                           np.float32) for k in agent.metric_names}
    start = 0
    if resume:
        state, gathered = checkpoint.restore(out_dir, resume_step, state, gathered)
        start = resume_step
        log(f"resumed from the checkpoint after chunk {start} of {n_chunks}")
    log(f"compiled in {compile_seconds:.1f} s; running {n_chunks - start} chunk(s) of"
        f" {chunk} episodes")

    every = cfg.sweep.checkpoint_every if out_dir is not None and n_processes == 1 else 0
    if n_processes > 1:
        log(f"process {jax.process_index()} of {n_processes}: {plan.n_local_runs} runs on"
            f" {jax.local_device_count()} local device(s); no checkpoints")
    t1 = time.perf_counter()
    bar = tqdm(total=n_ep, initial=min(start * chunk, n_ep), unit="ep",
               disable=not progress or jax.process_index() > 0, dynamic_ncols=True,
               mininterval=1.0)
    def dispatch(c, state):  # asynchronous: returns at once, the device works on chunk c
        episodes = shared(np.arange(c * chunk, (c + 1) * chunk, dtype=np.int32))
        return compiled(state, hp, prior, episodes, n_ep_arg, env_data)

    def checkpoint_due(c):
        return every and ((c + 1) % every == 0 or c + 1 == n_chunks)

    stop = False
    in_flight = dispatch(start, state) if start < n_chunks else None
    for c in range(start, n_chunks):
        state, metrics = in_flight
        stop = stop or stop_requested()
        save_now = every and (checkpoint_due(c) or stop)
        # A checkpoint's state is copied to the host first (waiting for chunk c), so that
        # chunk c + 1 may reuse its device buffers while the checkpoint is written.
        saved_state = jax.device_get(state) if save_now else None
        # Keep the device busy: queue chunk c + 1 before reading chunk c's metrics back,
        # updating the progress bar and writing the checkpoint. The computation is the
        # same either way, so the results are identical.
        in_flight = dispatch(c + 1, state) if c + 1 < n_chunks and not stop else None
        cols = slice(c * chunk, (c + 1) * chunk)
        copy_local_rows(metrics, gathered, cols)  # [G_pad, C] per metric; waits for chunk c
        bar.update(min(chunk, n_ep - c * chunk))
        if n_processes == 1:  # (process 0 sees only its own rows until the end)
            host = {k: v[:, cols] for k, v in gathered.items()}
            bar.set_postfix_str(_progress_postfix(host, vs, cfg.sweep.seeds, plan.points),
                                refresh=False)
        if save_now:
            checkpoint.save(out_dir, c + 1, saved_state, gathered, record,
                            cfg.sweep.keep_checkpoints)
        if stop and c + 1 < n_chunks:
            bar.close()
            raise SweepInterruptedError(f"interrupted after chunk {c + 1} of {n_chunks}"
                              + ("; checkpoint saved" if every else "; no checkpoint (none"
                                 " requested)"))
    bar.close()
    run_seconds = time.perf_counter() - t1
    if n_processes > 1:
        from jax.experimental import multihost_utils

        rows = local_rows(prog.sharding, plan.n_padded)
        shard_path = out_dir / SHARD_DIR / f"process-{jax.process_index()}.npz"
        shard_path.parent.mkdir(parents=True, exist_ok=True)
        from corerl_jax import results

        results.atomic_write(shard_path, lambda f: np.savez(
            f, rows=rows, **{k: v[rows] for k, v in gathered.items()}), binary=True)
        multihost_utils.sync_global_devices("corerl_jax.sweep: shards written")
        if jax.process_index() > 0:
            return None
        merge_shards(out_dir, gathered, n_processes)

    seeds = cfg.sweep.seeds
    # in the learner's order (a restored checkpoint's dict comes back sorted)
    n_cells = len(plan.points) * len(vs)
    stacked = {k: gathered[k][: plan.n_runs, :n_ep].reshape(n_cells, seeds, n_ep,
                                                          *agent.metric_shape(k))
               for k in agent.metric_names}
    # once diverged, a run stays flagged
    stacked["diverged"] = np.maximum.accumulate(np.nan_to_num(stacked["diverged"]), axis=-1)
    for c_idx, s_idx in zip(*np.nonzero(stacked["diverged"][..., -1]), strict=True):
        first = int(np.argmax(stacked["diverged"][c_idx, s_idx] > 0))
        where = grid_lib.point_label(plan.points[c_idx // len(vs)])
        log(f"warning: run {vs[c_idx % len(vs)].label}{' at ' + where if where else ''} seed"
            f" {s_idx} diverged (non-finite networks or"
            f" return) at episode {first}; it is excluded from summaries and figures")
    env_steps = plan.n_runs * (n_ep - min(start * chunk, n_ep)) * env.episode_steps
    return SweepOutput(cfg, vs, stacked, compile_seconds, run_seconds, env_steps, plan.n_devices,
                       np.asarray(agent.probe_states), plan.points,
                       "loaded" if compiled.loaded else "traced", setup_seconds)


# --- outputs -------------------------------------------------------------------------------
def result_columns(out: SweepOutput) -> dict[str, list | np.ndarray]:
    """The rows of results.csv, one per (axis point, variant, seed, episode), as columns.

    One column per axis, named as its key (``ddpg.actor_lr``), after the required ones;
    an adaptive row's ``lam_max`` is its point's (a ``mixing.lam_max`` axis) or the config's.
    """
    C, S, E = out.metrics["improvement"].shape
    n, V = C * S * E, len(out.variants)
    c_idx = np.repeat(np.arange(C), S * E)
    vs = [out.variants[i % V] for i in c_idx]
    points = [out.points[i // V] for i in c_idx]
    lam_max_key = "mixing.lam_max"
    cols: dict[str, list | np.ndarray] = {
        "algo": [out.cfg.algo] * n,
        "env": [out.cfg.env.name] * n,
        "variant": [v.label for v in vs],
        "lam_mode": [v.lam_mode for v in vs],
        "lam": np.array([v.lam for v in vs], np.float64),
        "lam_max": np.array([p.get(lam_max_key, v.lam_max) if v.lam_mode == "adaptive"
                             else v.lam_max for v, p in zip(vs, points, strict=True)],
                            np.float64),
        "seed": np.tile(np.repeat(np.arange(S), E), C),
        "episode": np.tile(np.arange(E), C * S),
    }
    for key in out.points[0]:
        cols[key] = np.array([p[key] for p in points], np.float64)
    for name, values in out.metrics.items():
        if values.ndim == 3:  # per-episode scalars; arrays (probe actions) go to probes.npz
            cols[name] = values.reshape(n).astype(np.float64)
    return cols


def _git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        res = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5, check=False)
        return res.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def meta(out: SweepOutput, argv: list[str] | None = None) -> dict:
    """``meta.json``: versions, device, host, XLA flags, git commit, config, argv, timings."""
    import importlib.metadata as md

    versions = {}
    for pkg in ("jax", "jaxlib", "flax", "optax", "chex", "brax", "numpy", "control", "corerl-jax"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    dev = jax.devices()[0]
    return {
        "versions": {"python": platform.python_version(), **versions},
        "device": {"platform": dev.platform, "kind": dev.device_kind,
                   "count": len(jax.devices()), "used": out.n_devices,
                   "processes": jax.process_count()},
        "host": {"machine": platform.machine(), "processor": platform.processor(),
                 "cores": os.cpu_count()},
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "git_commit": _git_commit(),
        "config": config_lib.to_dict(out.cfg),
        "argv": argv,
        # what a user waits for before the first chunk runs: the set-up (env, prior
        # synthesis, learner, plan), then tracing and compiling the programs
        "setup_seconds": out.setup_seconds,
        "compile_seconds": out.compile_seconds,
        # whether XLA's persistent cache was on (a warm cache loads instead of compiling)
        "compile_cache": bool(jax.config.jax_compilation_cache_dir),
        # "loaded": the chunk program came from the program cache (no tracing)
        "programs": out.programs,
        "run_seconds": out.run_seconds,
        "env_steps": out.env_steps,
        "env_steps_per_second": out.env_steps / max(out.run_seconds, 1e-9),
    }


def write_outputs(out: SweepOutput, out_dir: Path, argv: list[str] | None = None,
                  figures: bool = True) -> list[Path]:
    """Write results.csv, summary.csv, config.json, meta.json, probes.npz and the figures.

    ``summary.csv`` holds the bootstrap intervals per grid cell (:mod:`corerl_jax.stats`).

    Returns the paths written.
    """
    from corerl_jax import results

    out_dir.mkdir(parents=True, exist_ok=True)
    results.write_csv(out_dir / "results.csv", result_columns(out))
    config_text = json.dumps(config_lib.to_dict(out.cfg), indent=2)
    meta_text = json.dumps(meta(out, argv), indent=2)
    results.atomic_write(out_dir / "config.json", lambda f: f.write(config_text))
    results.atomic_write(out_dir / "meta.json", lambda f: f.write(meta_text))
    probes = results.atomic_write(out_dir / "probes.npz", lambda f: np.savez_compressed(
        f, probe_u_mix=out.metrics["probe_u_mix"], probe_states=out.probe_states,
        variants=np.array([v.label for _ in out.points for v in out.variants]),
        lam=np.array([v.lam for _ in out.points for v in out.variants]),
        **{k: np.array([p[k] for p in out.points for _ in out.variants])
           for k in out.points[0]}), binary=True)
    paths = [out_dir / "results.csv", out_dir / "config.json", out_dir / "meta.json", probes]
    from corerl_jax import stats

    paths.append(stats.write_summary(out_dir / stats.SUMMARY_FILENAME,
                                     stats.cell_summary(result_columns(out))))
    if figures:
        from corerl_jax import plot

        paths += plot.plot_dir(out_dir)
    return paths


# --- CLI -------------------------------------------------------------------------------------
def _parse_lams(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--lams: expected comma-separated numbers like 0,1,2,4, got {text!r}"
        ) from None


def _parse_axis(text: str) -> tuple[str, list[str]]:
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise argparse.ArgumentTypeError(f"--grid: expected KEY=v1,v2,... like"
                                         f" ddpg.actor_lr=1e-4,1e-3, got {text!r}")
    return key.strip(), [x.strip() for x in values.split(",") if x.strip()]


def build_parser() -> argparse.ArgumentParser:
    """The sweep's argument parser; its flags replace fields of the config's ``sweep:``."""
    p = argparse.ArgumentParser(
        prog="python -m corerl_jax.sweep",
        description="Run a seeds x lambda CORE-RL sweep as one compiled program.",
    )
    p.add_argument("config", help="YAML config (see configs/)")
    p.add_argument("--seeds", type=int, help="seeds per variant (sweep.seeds)")
    p.add_argument("--lams", type=_parse_lams, help="fixed lambdas, e.g. 0,1,2,4,8 (sweep.lams)")
    ad = p.add_mutually_exclusive_group()
    ad.add_argument("--adaptive", dest="adaptive", action="store_true", default=None,
                    help="also run the adaptive-lambda variant")
    ad.add_argument("--no-adaptive", dest="adaptive", action="store_false",
                    help="do not run the adaptive-lambda variant")
    p.add_argument("--grid", action="append", type=_parse_axis, metavar="KEY=V1,V2",
                   help="one more grid axis (repeatable): KEY a traced hyperparameter of the"
                   " learner, e.g. ddpg.actor_lr=1e-4,1e-3 (replaces sweep.axes[KEY])")
    p.add_argument("--episodes", type=int, help="episodes per run (sweep.episodes)")
    p.add_argument("--seed", type=int, help="base random seed (sweep.seed)")
    p.add_argument("--chunk-episodes", type=int, help="episodes per compiled call")
    p.add_argument("--host-devices", type=int,
                   help="CPU: split into this many XLA devices (default: one per core)")
    p.add_argument("--out", type=Path, default=Path("runs/sweep"), help="output directory")
    again = p.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true",
                       help="continue the sweep in --out from its newest checkpoint")
    again.add_argument("--overwrite", action="store_true",
                       help="replace the results and checkpoints already in --out")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="do not use the persistent XLA compilation cache (also:"
                   f" {compile_cache_lib.ENV_OFF}=1; folder: {compile_cache_lib.ENV_DIR},"
                   " default ~/.cache/corerl_jax/xla)")
    dist = p.add_argument_group(
        "several processes (docs/scale.md)",
        "With --distributed, jax.distributed.initialize() takes each value from its flag,"
        " else as JAX documents: JAX_COORDINATOR_ADDRESS, or a detected cluster (SLURM,"
        " Open MPI, Kubernetes, Cloud TPU). --out must be shared by all processes.")
    dist.add_argument("--distributed", action="store_true",
                      help="run the grid over the devices of several processes")
    dist.add_argument("--coordinator", metavar="HOST:PORT",
                      help="address of process 0's coordinator service")
    dist.add_argument("--num-processes", type=int, help="number of processes")
    dist.add_argument("--process-id", type=int, help="this process's index, 0..N-1")
    return p


def start_distributed(args: argparse.Namespace) -> None:
    """``jax.distributed.initialize`` from the flags (None: JAX's own detection)."""
    if not args.distributed:
        if args.coordinator or args.num_processes is not None or args.process_id is not None:
            raise ConfigError("--coordinator, --num-processes and --process-id need"
                              " --distributed")
        return
    if args.resume:
        raise ConfigError("--resume: not supported with --distributed (no checkpoints are"
                          " taken in a multi-process sweep)")
    jax.distributed.initialize(coordinator_address=args.coordinator,
                               num_processes=args.num_processes, process_id=args.process_id)


def apply_overrides(cfg: Config, args: argparse.Namespace) -> Config:
    """``cfg`` with the ``sweep:`` fields given on the command line replaced, re-validated."""
    s = cfg.sweep
    changes = {
        "seeds": args.seeds, "lams": args.lams, "adaptive": args.adaptive,
        "episodes": args.episodes, "seed": args.seed, "chunk_episodes": args.chunk_episodes,
        "host_devices": args.host_devices,
    }
    if getattr(args, "grid", None):  # values are checked (and typed) by config.validate
        changes["axes"] = {**s.axes, **dict(args.grid)}
    s = dataclasses.replace(s, **{k: v for k, v in changes.items() if v is not None})
    return config_lib.validate(dataclasses.replace(cfg, sweep=s))


OUTPUT_FILES = ("results.csv", "summary.csv", "config.json", "meta.json", "probes.npz",
                "improvement.png", "lambda_tradeoff.png")


def check_out_dir(out: Path, *, resume: bool, overwrite: bool) -> None:
    """Refuse an unusable output directory before anything long starts."""
    from corerl_jax import checkpoint

    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    existing = [f for f in (*OUTPUT_FILES, checkpoint.DIRNAME, SHARD_DIR) if (out / f).exists()]
    if existing and not (resume or overwrite):
        raise ConfigError(
            f"--out: {out} already holds {', '.join(existing)}; pass --resume to continue"
            " that sweep or --overwrite to replace it (results are never overwritten silently)"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-probe-{os.getpid()}"  # processes may share --out
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"--out: {out} is not writable ({e.strerror or e})") from None


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (``python -m corerl_jax.sweep``, ``corerl-sweep``); returns the exit status.

    0: done; 2: bad config, memory or checkpoint; 130: interrupted at a chunk boundary.
    """
    from corerl_jax import checkpoint

    argv = sys.argv[1:] if argv is None else argv
    args = build_parser().parse_args(argv)
    stop = {"requested": False}

    def on_sigint(signum, frame):
        if stop["requested"]:  # a second Ctrl-C: stop now
            raise KeyboardInterrupt
        stop["requested"] = True
        print("\ninterrupt: stopping after the current chunk (Ctrl-C again to abort now)",
              file=sys.stderr)

    try:
        start_distributed(args)
        cfg = apply_overrides(config_lib.load(args.config), args)
        check_out_dir(args.out, resume=args.resume, overwrite=args.overwrite)
        # several processes must stop together: there Ctrl-C (or the launcher) ends all
        previous = signal.signal(signal.SIGINT, on_sigint if not args.distributed
                                 else signal.default_int_handler)
        try:
            out = run(cfg, progress=not args.no_progress, out_dir=args.out, resume=args.resume,
                      stop_requested=lambda: stop["requested"],
                      compile_cache=not args.no_compile_cache, overwrite=args.overwrite)
        finally:
            signal.signal(signal.SIGINT, previous)
    except (ConfigError, MemoryError, checkpoint.ResumeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except SweepInterruptedError as e:
        if checkpoint.latest_step(args.out) is None:
            print(f"{e}.", file=sys.stderr)
        else:
            print(f"{e}. Resume with:\n  python -m corerl_jax.sweep {args.config} --out"
                  f" {args.out} --resume  (plus the same flags as this run)", file=sys.stderr)
        return 130
    if out is None:  # --distributed, not process 0: its rows are in the shards
        print(f"process {jax.process_index()}: wrote {args.out / SHARD_DIR}")
        return 0
    paths = write_outputs(out, args.out, argv, figures=not args.no_figures)
    from corerl_jax import stats

    print(stats.format_table(stats.cell_summary(result_columns(out))), end="")  # = summary.csv
    print(f"{out.env_steps / out.run_seconds:,.0f} env steps/s over {out.run_seconds:.1f} s"
          f" (compile {out.compile_seconds:.1f} s); wrote:")
    for path in paths:
        print(f"  {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
