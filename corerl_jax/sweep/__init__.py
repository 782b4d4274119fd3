"""Run a whole seeds x lambda study as ONE compiled program: ``python -m corerl_jax.sweep``.

    python -m corerl_jax.sweep configs/cartpole_ddpg_cpu.yaml --out runs/cartpole

The grid (fixed-lambda variants, the adaptive variant, seeds) is flattened to one axis,
vmapped, and split over all local devices with ``jax.sharding``; on a CPU the host is
split into one XLA device per core (one XLA:CPU program uses about one core however
wide the vmap). Training runs in chunks of episodes; between chunks the host shows
progress. Outputs in ``--out``: ``results.csv``, ``summary.csv`` (bootstrap intervals per
cell, also printed as a table with a lambda recommendation), ``config.json``,
``meta.json``, ``probes.npz``, ``improvement.png``, ``lambda_tradeoff.png`` and
``lambda.png``.

With ``--distributed`` several processes (on one or many machines) run the same grid
through JAX's multi-process runtime (``jax.distributed.initialize``): the mesh spans the
devices of every process, each process computes and writes its own rows
(``--out/shards/``), and process 0 merges them into the outputs above (docs/scale.md).

The package reads top to bottom in the order a sweep runs:

- :mod:`.build`: the env, the prior(s) and the learner of a config;
- :mod:`.plan`: what will run (grid, devices, padding) and its memory, before compiling;
- :mod:`.program`: the two jitted programs (init and chunk) and the program cache;
- :mod:`.runner`: :func:`run`, the chunk loop with progress and checkpoints;
- :mod:`.saving`: when the loop checkpoints, and resuming (every process its own rows);
- :mod:`.stops`: how a sweep ends early (a stop signal, a write error), checkpointed;
- :mod:`.outdir`: what a study owns in its folder, the folder's lock, the free-disk check;
- :mod:`.outputs`: results.csv, summary.csv, meta.json, probes.npz and the figures.
- :mod:`.live`: results.csv and progress.json kept current while it runs;
- :mod:`.trackers`: TensorBoard, MLflow and W&B runs (``--log``), one per variant and seed;
  :mod:`.tracker_checks` checks them before compiling, :mod:`.delivery` makes a network
  tracker's calls on a worker thread.

The command line is :mod:`corerl_jax.cli`. Importing this package imports no jax: the
names below are loaded from their modules on first use, so that ``python -m
corerl_jax.sweep`` can configure the host devices before jax starts.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "build": ("make_env", "make_prior", "make_priors", "make_agent"),
    "plan": ("Plan", "available_memory_bytes", "make_plan", "describe", "check_memory"),
    "program": ("Compiled", "with_env_data", "compile_sweep", "compile_programs",
                "to_devices"),
    "runner": ("SweepOutput", "SweepInterruptedError", "SHARD_DIR", "Prepared", "prepare",
               "compile_prepared", "CompileCost", "compile_only",
               "checkpoint_record", "copy_local_rows", "local_rows", "merge_shards", "run",
               "run_chunks", "start_checkpoints", "gather_processes", "stack_metrics"),
    "outputs": ("OUTPUT_FILES", "meta", "write_outputs"),
    "rows": ("result_columns",),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
_CLI = ("main", "build_parser", "apply_overrides", "check_out_dir", "make_out_dir",
        "stop_handlers", "start_distributed",
        "prepare_process", "ConfigError", "_parse_lams", "_parse_axis")

__all__ = sorted([*_WHERE, *_CLI])


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    elif name in _CLI:
        cli = importlib.import_module(f"{__name__.rpartition('.')[0]}.cli")
        value = getattr(cli, name)
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value  # later lookups (and monkeypatch) see a plain attribute
    return value
