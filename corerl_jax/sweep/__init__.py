"""Run a whole seeds x lambda study as ONE compiled program: ``python -m corerl_jax.sweep``.

The grid is one vmapped axis split over the local devices (on a CPU one XLA device per
core), trained in chunks of episodes; docs/sweep.md draws the modules and docs/scale.md
``--distributed``. Importing this package imports no jax, so the CLI can set the host
devices first.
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
