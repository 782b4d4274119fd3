"""``run``: plan, compile, then the chunk loop with progress and checkpoints."""

from __future__ import annotations

import dataclasses
import math
import time
import warnings
from pathlib import Path

import jax
import numpy as np
from jax.sharding import NamedSharding

from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax.config import Config, ConfigError
from corerl_jax.runtime import compile_cache as compile_cache_lib
from corerl_jax.sweep import divergence, saving
from corerl_jax.sweep.build import make_agent, make_env, make_prior, make_priors
from corerl_jax.sweep.plan import Plan, check_memory, describe, disk_estimate, make_plan
from corerl_jax.sweep.program import Compiled, compile_programs, compile_sweep, to_devices
from corerl_jax.sweep.stops import SweepInterruptedError as SweepInterruptedError  # re-export
from corerl_jax.sweep.stops import as_disk_error, close_live, stopped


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
    """What :func:`run` returns: the whole grid's per-episode metrics and its costs.

    ``metrics`` are ``[K * V, S, E]`` (``probe_u_mix [K * V, S, E, P, A]``), cell ``k * V + v``
    being variant ``v`` at axis point ``points[k]``.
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
    # the env's data report (per file: windows kept and dropped, why), None without data
    data_report: dict | None = None
    live: object = None  # the live outputs (corerl_jax.sweep.live), finished by write_outputs
    # the final policies on the host (corerl_jax.sweep.export.Exported), None if not held
    policies: object = None
    env: object = None  # the sweep's env (its sizes and bounds go with the policies)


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
            name = v.short_label
            parts.append(f"{name} {np.mean(per_seed):+.0f}±{np.std(per_seed):.0f}"
                         if per_seed.size else f"{name} diverged")
        head = ", ".join(f"{key.partition('.')[2]}={x:g}" for key, x in point.items())
        groups.append((f"{head}: " if head else "") + " | ".join(parts))
    return "; ".join(groups)


SHARD_DIR = "shards"  # per-process results of a --distributed sweep


def checkpoint_record(cfg: Config, plan: Plan, built: tuple | None = None) -> dict:
    """What must match for a checkpoint to be resumed; ``built`` adds the code run."""
    c = config_lib.to_dict(cfg)
    for key in ("host_devices", "checkpoint_every", "checkpoint_minutes", "keep_checkpoints"):
        c["sweep"].pop(key)  # host_devices: compared through n_devices below
    c["sweep"].pop("log", None)  # trackers change no result: a resume may add or drop one
    record = {"config": c, "n_devices": plan.n_devices, "n_padded": plan.n_padded}
    if built is not None:
        from corerl_jax.runtime import checkpoint

        record["code"] = checkpoint.code_record(cfg, *built)
    return record


@dataclasses.dataclass
class Prepared:
    """A sweep built on the host and placed on its devices, before anything compiles."""

    cfg: Config
    env: object
    agent: object
    plan: Plan
    prog: Compiled
    hp: object
    seed_idx: object
    prior: object
    env_data: dict
    record: dict  # what a checkpoint must match to be resumed
    setup_seconds: float

    def shared(self, x):
        """``x`` (host values) copied to every device of the mesh."""
        return to_devices(x, self.prog.replicated)

    @property
    def chunk(self) -> int:
        """Episodes per compiled call."""
        return min(self.cfg.sweep.chunk_episodes, self.cfg.sweep.episodes)

    @property
    def n_chunks(self) -> int:
        """Compiled calls of the whole sweep (the last may run past ``episodes``)."""
        return math.ceil(self.cfg.sweep.episodes / self.chunk)


def prepare(cfg: Config, *, log=print) -> Prepared:
    """Env, prior(s), learner and plan of ``cfg``, checked before compiling; the grid on devices."""
    t_setup = time.perf_counter()
    cfg = config_lib.validate(cfg)  # a config built with dataclasses.replace is checked too
    if cfg.sweep.log:  # a missing tracker library: an error before anything is built
        from corerl_jax.sweep.trackers import check_installed

        check_installed(cfg.sweep.log)
    log(f"setup: the {cfg.env.name} env, its {cfg.prior.kind} prior, the {cfg.algo} learner")
    env = make_env(cfg)
    report = getattr(env, "data_report", None)
    if report is not None:  # what the data source kept and dropped, per file, and why
        for line in report.lines():
            log(line)
    prior = make_prior(cfg, env)
    priors = make_priors(cfg, env, grid_lib.axis_points(cfg))  # a prior.* axis: one per point
    agent = make_agent(cfg, env)
    plan = make_plan(cfg, agent)
    log(describe(plan, cfg))
    check_memory(plan)
    vs = plan.variants
    if priors is not None:
        prior = grid_lib.pad(grid_lib.per_run(priors, len(vs), cfg.sweep.seeds), plan.n_padded)
    # Everything is built on the host and transferred: only init and the chunk compile.
    hp = grid_lib.pad(grid_lib.hparams(cfg, vs), plan.n_padded)
    seed_idx = grid_lib.pad(grid_lib.seed_indices(cfg, len(plan.points) * len(vs)),
                            plan.n_padded)
    prog = compile_sweep(agent, plan.n_devices, prior_per_run=priors is not None)
    return Prepared(
        cfg, env, agent, plan, prog, to_devices(hp, prog.sharding),
        to_devices(seed_idx, prog.sharding),
        to_devices(prior, prog.replicated if priors is None else prog.sharding),
        to_devices(prog.env_data, prog.replicated),
        checkpoint_record(cfg, plan, (env, agent, prior, priors)),
        time.perf_counter() - t_setup)


def compile_prepared(sw: Prepared, cache_dir: Path | None, *, log=print):
    """``(state, compiled, seconds)``: init run, chunk compiled or loaded from ``cache_dir``."""
    from corerl_jax.sweep.program import program_context

    t0 = time.perf_counter()
    episodes0 = sw.shared(np.arange(sw.chunk, dtype=np.int32))
    n_ep_arg = sw.shared(np.int32(sw.cfg.sweep.episodes))
    state, compiled = compile_programs(
        sw.prog, (sw.shared(np.uint32(sw.cfg.sweep.seed)), sw.seed_idx, sw.hp),
        lambda state: (state, sw.hp, sw.prior, episodes0, n_ep_arg, sw.env_data),
        context=program_context(sw.cfg, sw.agent),
        folder=compile_cache_lib.programs_dir(cache_dir),
        log=log)
    return state, compiled, time.perf_counter() - t0


@dataclasses.dataclass
class CompileCost:
    """What :func:`compile_only` measured; the chunk was ``"loaded"`` or ``"traced"``."""

    setup_seconds: float
    compile_seconds: float
    programs: str


def compile_only(cfg: Config, *, compile_cache: bool = True, log=print) -> CompileCost:
    """Set up and compile the sweep of ``cfg`` as :func:`run` does, and run nothing.

    With ``compile_cache`` it fills the persistent caches so the next :func:`run` starts
    warm (on the same devices: call :func:`corerl_jax.cli.prepare_process` first).
    """
    cache_dir = compile_cache_lib.enable() if compile_cache else None
    sw = prepare(cfg, log=log)
    _, compiled, seconds = compile_prepared(sw, cache_dir, log=log)
    return CompileCost(sw.setup_seconds, seconds, "loaded" if compiled.loaded else "traced")


def run(cfg: Config, *, progress: bool = True, log=print, out_dir: Path | None = None,
        resume: bool = False, stop_requested=lambda: False,
        compile_cache: bool = True, overwrite: bool = False) -> SweepOutput | None:
    """Run the sweep of ``cfg``; returns per-episode metrics shaped ``[V, S, E]``.

    ``overwrite`` clears ``out_dir`` only once everything is built, so a bad config loses
    nothing. With ``out_dir`` it checkpoints (by time, chunks, at the end, on
    ``stop_requested()``, then :class:`SweepInterruptedError`); ``resume`` continues with
    identical results; a write error is a one-line ``DiskError``. Under ``jax.distributed``
    processes other than 0 return None.
    """
    n_processes = jax.process_count()
    if n_processes > 1 and out_dir is None:
        raise ConfigError("--distributed: needs --out (a directory every process can write)")
    cache_dir = compile_cache_lib.enable() if compile_cache else None
    sw = prepare(cfg, log=log)
    cfg, plan = sw.cfg, sw.plan
    from corerl_jax.sweep import tracker_checks

    # a tracker that cannot work, a mismatched checkpoint, too little disk: refused before
    # compiling anything (the trackers first, as --overwrite then removes checkpoints)
    tracker_checks.check_trackers(cfg, out_dir)
    candidates = start_checkpoints(sw, out_dir, resume=resume, overwrite=overwrite, log=log)

    state, compiled, compile_seconds = compile_prepared(sw, cache_dir, log=log)
    # Host copy of every per-episode metric, [G_pad, n_chunks * chunk], NaN until run.
    gathered = {k: np.full((plan.n_padded, sw.n_chunks * sw.chunk, *sw.agent.metric_shape(k)),
                           np.nan, np.float32) for k in sw.agent.metric_names}
    start = 0
    rows = local_rows(sw.prog.sharding, plan.n_padded)
    if resume:
        start, state = saving.restore(out_dir, candidates, state, gathered, rows, log=log)
        log(f"resumed from the checkpoint after chunk {start} of {sw.n_chunks}")
    log(f"compiled in {compile_seconds:.1f} s; running {sw.n_chunks - start} chunk(s) of"
        f" {sw.chunk} episodes")
    if n_processes > 1:
        log(f"process {jax.process_index()} of {n_processes}: {plan.n_local_runs} runs on"
            f" {jax.local_device_count()} local device(s)")

    try:
        live = start_live(sw, out_dir, gathered, start, resume=resume, log=log)
    except OSError as e:  # nothing ran yet: nothing to checkpoint
        raise as_disk_error(e) from None
    t1 = time.perf_counter()
    saver = saving.Saver(sw, out_dir, start, rows)
    try:
        state = run_chunks(sw, compiled, state, gathered, start, saver=saver,
                           progress=progress, stop_requested=stop_requested, watch=live)
    except BaseException as e:
        if live is not None:  # trackers flushed and closed; results.csv holds the rows so far
            close_live(live, e)
        raise
    run_seconds = time.perf_counter() - t1
    if n_processes > 1 and not gather_processes(sw, gathered, out_dir):
        return None
    from corerl_jax.sweep import export as export_lib

    policies = export_lib.from_sweep(sw, state)
    n_ep = cfg.sweep.episodes
    env_steps = plan.n_runs * (n_ep - min(start * sw.chunk, n_ep)) * sw.env.episode_steps
    return SweepOutput(cfg, plan.variants, stack_metrics(sw, gathered, log), compile_seconds,
                       run_seconds, env_steps, plan.n_devices, np.asarray(sw.agent.probe_states),
                       plan.points, "loaded" if compiled.loaded else "traced",
                       sw.setup_seconds, data_report(sw.env), live, policies, sw.env)


def start_live(sw: Prepared, out_dir: Path | None, gathered: dict, start: int, *,
               resume: bool, log=print):
    """The live outputs in ``out_dir``, written by process 0 (the others relay their rows)."""
    if out_dir is None:
        return None
    from corerl_jax.sweep import live, trackers

    relay = None
    if jax.process_count() > 1:
        relay = live.Relay(local_rows(sw.prog.sharding, sw.plan.n_padded))
        relay.fill(gathered, 0, min(start * sw.chunk, sw.cfg.sweep.episodes))
        if jax.process_index() > 0:
            return live.Follower(sw, relay)
    return live.LiveOutputs(sw, out_dir, gathered, start, trackers.open_trackers(
        sw.cfg, sw.plan, out_dir, resume=resume, log=log), relay=relay)


def data_report(env) -> dict | None:
    """The env's data report as a plain dict, or None when the env reads no data."""
    report = getattr(env, "data_report", None)
    return None if report is None else report.as_dict()


def run_chunks(sw: Prepared, compiled, state, gathered: dict, start: int, *,
               saver: saving.Saver, progress: bool, stop_requested, watch=None):
    """Run chunks ``start..`` into ``gathered``, checkpointing when ``saver`` says so;
    returns the final state.

    ``stop_requested()`` is read after chunk ``c`` and before ``c + 1`` is queued, so a stop
    ends the sweep after the running chunk (checkpointed) with :class:`SweepInterruptedError`;
    an OSError of ``watch.chunk_done`` does the same and is raised as ``DiskError``.
    """
    from tqdm import tqdm

    cfg, plan, chunk, n_chunks = sw.cfg, sw.plan, sw.chunk, sw.n_chunks
    n_ep, single = cfg.sweep.episodes, jax.process_count() == 1
    n_ep_arg = sw.shared(np.int32(n_ep))
    bar = tqdm(total=n_ep, initial=min(start * chunk, n_ep), unit="ep",
               disable=not progress or jax.process_index() > 0, dynamic_ncols=True,
               mininterval=1.0)

    def dispatch(c, state):  # asynchronous: returns at once, the device works on chunk c
        episodes = sw.shared(np.arange(c * chunk, (c + 1) * chunk, dtype=np.int32))
        return compiled(state, sw.hp, sw.prior, episodes, n_ep_arg, sw.env_data)

    stop, failure, done = 0, None, start
    in_flight = dispatch(start, state) if start < n_chunks else None
    try:
        for c in range(start, n_chunks):
            state, metrics = in_flight
            # Wait for chunk c before reading the stop flag: a signal that came while it
            # ran stops the sweep after it. The device idles only while chunk c + 1 is
            # queued; the host's work on chunk c below still overlaps chunk c + 1.
            jax.block_until_ready((state, metrics))
            asked = saving.WRITE_FAILED if failure is not None else stop_requested()
            save_now, stop = saver.decide(c + 1, n_chunks, stop or int(asked or 0))
            done = c + 1
            # A checkpoint's state is copied to the host first, so that chunk c + 1 may
            # reuse its device buffers while the checkpoint is written.
            saved_state = saver.snapshot(state) if save_now else None
            # Keep the device busy: queue chunk c + 1 before reading chunk c's metrics
            # back, updating the progress bar and writing the checkpoint. The computation
            # is the same either way, so the results are identical.
            in_flight = dispatch(c + 1, state) if c + 1 < n_chunks and not stop else None
            cols = slice(c * chunk, (c + 1) * chunk)
            copy_local_rows(metrics, gathered, cols)  # [G_pad, C] per metric
            if watch is not None and failure is None:
                try:
                    watch.chunk_done(c, gathered)
                except OSError as e:  # stop after the chunk in flight, checkpointed
                    failure = as_disk_error(e)
            bar.update(min(chunk, n_ep - c * chunk))
            if single:  # (process 0 sees only its own rows until the end)
                host = {k: v[:, cols] for k, v in gathered.items()}
                bar.set_postfix_str(_progress_postfix(host, plan.variants, cfg.sweep.seeds,
                                                      plan.points), refresh=False)
            if save_now:  # written in the background while chunk c + 1 runs
                saver.submit(c + 1, saved_state, gathered)
            if in_flight is None:
                break
        stopped(saver, stop, failure, done, n_chunks)
    finally:
        bar.close()
        saver.close()
    return state


def start_checkpoints(sw: Prepared, out_dir: Path | None, *, resume: bool, overwrite: bool,
                      log=print) -> list[int]:
    """Before compiling: the steps to resume from (``ResumeError``), old files removed, disk."""
    from corerl_jax.runtime import checkpoint
    from corerl_jax.sweep import outdir

    if out_dir is None:
        if resume:
            raise checkpoint.ResumeError("--resume: needs an output directory")
        return []
    process, n_processes = jax.process_index(), jax.process_count()
    saving.check_same_config(sw.record)
    candidates = (checkpoint.check_resumable(out_dir, sw.record, process, n_processes,
                                             log=log) if resume else [])
    if overwrite:
        if process == 0:
            try:
                removed = outdir.clear_study(out_dir)
            except OSError as e:
                raise as_disk_error(e) from None
            if removed:
                names = ", ".join(p.name for p in removed)
                log(f"--overwrite: removed the earlier study's {names}")
        saving.agree([0])  # the other processes write nothing before the folder is clear
    folder = checkpoint.root(out_dir, process, n_processes)
    for path in checkpoint.clean_temporary(folder):
        log(f"removed the unfinished checkpoint write {path}")
    floats = sum(math.prod(sw.agent.metric_shape(k)) for k in sw.agent.metric_names)
    need, what = disk_estimate(sw.plan, sw.cfg, floats, process)
    if resume and folder.is_dir():  # the kept checkpoints are already on disk
        need -= sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())
    free = outdir.free_bytes(out_dir)
    log(f"disk estimate: {max(need, 0) / 1e9:.2f} GB ({what}); free"
        f" {'unknown' if free is None else f'{free / 1e9:.2f} GB'} in {out_dir}")
    outdir.check_disk(out_dir, need, what)
    return candidates


def gather_processes(sw: Prepared, gathered: dict, out_dir: Path) -> bool:
    """Write this process's rows; process 0 merges every shard and returns True."""
    from jax.experimental import multihost_utils

    from corerl_jax.runtime import atomic

    rows = local_rows(sw.prog.sharding, sw.plan.n_padded)
    shard_path = out_dir / SHARD_DIR / f"process-{jax.process_index()}.npz"
    try:  # the final checkpoint is written: --resume redoes this
        shard_path.parent.mkdir(parents=True, exist_ok=True)
        atomic.atomic_write(shard_path, lambda f: np.savez(
            f, rows=rows, **{k: v[rows] for k, v in gathered.items()}), binary=True)
    except OSError as e:
        raise as_disk_error(e, "this process's rows", shard_path) from None
    multihost_utils.sync_global_devices("corerl_jax.sweep: shards written")
    if jax.process_index() > 0:
        return False
    merge_shards(out_dir, gathered, jax.process_count())
    return True


def stack_metrics(sw: Prepared, gathered: dict, log=print) -> dict:
    """``gathered`` ``[G_pad, E]`` as ``[K * V, S, E]``, padding dropped; logs diverged runs."""
    cfg, plan, agent = sw.cfg, sw.plan, sw.agent
    seeds, n_ep, vs = cfg.sweep.seeds, cfg.sweep.episodes, plan.variants
    # in the learner's order (a restored checkpoint's dict comes back sorted)
    n_cells = len(plan.points) * len(vs)
    stacked = {k: gathered[k][: plan.n_runs, :n_ep].reshape(n_cells, seeds, n_ep,
                                                          *agent.metric_shape(k))
               for k in agent.metric_names}
    # once diverged, a run stays flagged
    stacked["diverged"] = np.maximum.accumulate(np.nan_to_num(stacked["diverged"]), axis=-1)
    if np.any(stacked["diverged"][..., -1] > 0):
        for line in divergence.report(stacked, _cell_labels(plan), _probe_check(sw)):
            log(line)
    return stacked


def _cell_labels(plan: Plan) -> list[str]:
    """``lam=4`` or ``lam=4 at actor_lr=0.001`` per grid cell, in the metrics' order."""
    out = []
    for point in plan.points:
        where = grid_lib.point_label(point)
        out += [f"{v.name}{' at ' + where if where else ''}" for v in plan.variants]
    return out


def _probe_check(sw: Prepared) -> dict | None:
    """:func:`divergence.probe_check` with the sweep's (first) prior; None if it fails."""
    prior = jax.device_get(sw.prior)
    if grid_lib.prior_keys(sw.cfg):
        prior = jax.tree.map(lambda x: x[0], prior)
    try:
        return divergence.probe_check(sw.env, prior, sw.agent.probe_states)
    except Exception:  # a diagnosis only: the warning goes out without it
        return None
