"""The sweep's two jitted programs (init and chunk), sharded over the grid axis."""

from __future__ import annotations

import concurrent.futures
import copy
import dataclasses
import time

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from corerl_jax import grid as grid_lib
from corerl_jax.runtime import program_cache
from envs_jax import xla_cpu


@dataclasses.dataclass
class Compiled:
    """The sweep's jitted ``init`` and ``chunk`` (state donated), the grid axis ``G`` on devices.

    ``init(base_seed [], seed_idx [G], hp [G]) -> state [G, ...]``; ``chunk(state, hp, prior,
    episodes [C], n_episodes [], env_data) -> (state, metrics [G, C, ...])``.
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
    """Jitted ``vmap(init)`` and ``vmap(run_chunk)``; ``prior_per_run``: stacked ``[G, ...]``."""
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

    Init is compiled, not loaded from the program cache (loading the on-policy learners'
    init crashes XLA:CPU). It runs on a second thread while this one traces the chunk, so
    the two overlap with the programs a sequential start builds. Both are lowered with
    :func:`envs_jax.xla_cpu.unrolled_threefry`.
    """
    t0 = time.perf_counter()
    log("compile 1/2: tracing the init program; compiling and running it on a second thread")
    with xla_cpu.unrolled_threefry(), concurrent.futures.ThreadPoolExecutor(1) as pool:
        init_lowered = prog.init.lower(*init_args)
        init_done = pool.submit(lambda: init_lowered.compile()(*init_args))
        try:
            log("compile 2/2: the chunk program: "
                + ("looking it up in the program cache, else tracing and compiling it (XLA)"
                   if folder is not None else "tracing and compiling it (XLA)"))
            compiled = program_cache.compile_program(
                prog.chunk, chunk_args(init_lowered.out_info), name="chunk", context=context,
                folder=folder, devices=prog.sharding.mesh.devices.flat, log=log)
        finally:
            state = init_done.result()
    how = "loaded from the program cache" if compiled.loaded else "traced and compiled"
    log(f"compile: the chunk program {how}; both ready after {time.perf_counter() - t0:.1f} s")
    return state, compiled


# sweep fields that are data of the chunk program (its arguments) or no part of it
SWEEP_DATA = ("lams", "seed", "episodes", "checkpoint_every", "checkpoint_minutes",
              "keep_checkpoints", "log")


def traced_abstract(struct):
    """A learner struct with each traced value replaced by its kind (``hp`` is not a constant)."""
    from corerl_jax.fields import traced_names

    zero_matters = getattr(type(struct), "ZERO_COMPILES_OUT", ())
    values = {}
    for name in traced_names(type(struct)):
        v = getattr(struct, name)
        if dataclasses.is_dataclass(v):
            values[name] = traced_abstract(v)
        else:
            values[name] = f"traced {type(v).__name__}" + (
                f", zero={v == 0}" if name in zero_matters else "")
    return struct.replace(**values)


def program_context(cfg, agent):
    """What the chunk program's key holds besides its inputs' shapes.

    Static learner fields, env and prior sections and the sweep fields that shape it; traced
    values, seed, episodes, checkpoints and trackers are data (tests/test_program_key.py).
    """
    sweep = {f.name: getattr(cfg.sweep, f.name) for f in dataclasses.fields(cfg.sweep)
             if f.name not in SWEEP_DATA}
    sweep["axes"] = {k: len(v) for k, v in cfg.sweep.axes.items()}
    learner = copy.copy(agent)
    learner.config = traced_abstract(agent.config)
    return {"algo": cfg.algo, "env": cfg.env, "prior": cfg.prior, "sweep": sweep,
            "learner": traced_abstract(cfg.learner), "agent": learner}


def to_devices(tree, sharding: NamedSharding):
    """Host leaves as global arrays; each process places only its own shards."""
    def put(x):
        x = np.asarray(x)
        return jax.make_array_from_callback(x.shape, sharding, lambda index: x[index])

    return jax.tree.map(put, tree)
