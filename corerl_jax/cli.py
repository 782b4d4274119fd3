"""The one launcher of a sweep: ``python -m corerl_jax.sweep`` and ``corerl-sweep``.

:func:`main` sets the host devices and XLA's log level before anything imports jax, so
both entry points give the same devices, output and checkpoints. Imports no jax.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import signal
import sys
from pathlib import Path
from typing import Any

import yaml

from corerl_jax import config as config_lib
from corerl_jax.config import ConfigError
from corerl_jax.runtime.hostdevices import configure_host_devices


def prepare_process(argv: list[str], config: Any = None) -> None:
    """Host devices and XLA's C++ log level, set before jax is imported (else a no-op).

    The count is ``--host-devices``, else the config's ``sweep.host_devices`` (``config``,
    else the first argument that names a config file), else one per core. Loading cached
    programs logs harmless lines, hundreds on a warm start; errors still reach Python. Set
    TF_CPP_MIN_LOG_LEVEL=0 to see the log.
    """
    if "jax" in sys.modules:
        return
    if config is None:
        config = next((a for a in argv if not a.startswith("-") and _is_config(a)), None)
    declared = None if config is None else declared_host_devices(config)
    configure_host_devices(argv, declared)
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "3")


def declared_host_devices(config: Any) -> int | None:
    """``sweep.host_devices`` as the config declares it (a path, a packaged name, a mapping
    or a Config), read without importing jax, so it can be applied before jax starts.
    None where it declares none or the config cannot be read (validation reports that)."""
    if isinstance(config, config_lib.Config):
        n = config.sweep.host_devices
    else:
        if isinstance(config, str | os.PathLike):
            try:
                config = yaml.safe_load(config_lib.find_file(config).read_text())
            except (ConfigError, OSError, yaml.YAMLError):
                return None
        sweep = config.get("sweep") if isinstance(config, dict) else None
        n = sweep.get("host_devices") if isinstance(sweep, dict) else None
    return n if isinstance(n, int) and not isinstance(n, bool) and n > 0 else None


def _is_config(arg: str) -> bool:
    try:
        return config_lib.find_file(arg).suffix in (".yaml", ".yml")
    except ConfigError:
        return False


def _parse_rules(text: str) -> tuple[str, ...]:
    """``paper,scaled`` -> ``("paper", "scaled")`` (names are checked by config.validate)."""
    out = tuple(x.strip() for x in text.split(",") if x.strip())
    if not out:
        raise argparse.ArgumentTypeError(f"--rules: expected names like paper,scaled, got {text!r}")
    return out


def _parse_lams(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--lams: expected comma-separated numbers like 0,1,2,4, got {text!r}"
        ) from None


def _parse_log(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _parse_axis(text: str) -> tuple[str, list[str]]:
    key, sep, values = text.partition("=")
    if not sep or not key.strip() or not values.strip():
        raise argparse.ArgumentTypeError(f"--grid: expected KEY=v1,v2,... like"
                                         f" ddpg.actor_lr=1e-4,1e-3, got {text!r}")
    return key.strip(), [x.strip() for x in values.split(",") if x.strip()]


def build_parser() -> argparse.ArgumentParser:
    """The sweep's argument parser; its flags replace fields of the config's ``sweep:``."""
    from corerl_jax.runtime import compile_cache as compile_cache_lib

    p = argparse.ArgumentParser(
        prog="python -m corerl_jax.sweep",
        description="Run a seeds x lambda CORE-RL sweep as one compiled program.",
    )
    p.add_argument("config", nargs="?",
                   help="a YAML config's path, or a packaged config's name (--list-configs)")
    info = p.add_argument_group("the packaged configs and the version (then exit)")
    info.add_argument("--list-configs", action="store_true",
                      help="list the packaged configs' names, each with its purpose")
    info.add_argument("--show-config", metavar="NAME",
                      help="print a config to copy and edit (--show-config NAME > my.yaml);"
                      " what it needs from outside the package goes to stderr")
    info.add_argument("--version", action="version", version=f"corerl-jax {_version()}")
    p.add_argument("--seeds", type=int, help="seeds per variant (sweep.seeds)")
    p.add_argument("--lams", type=_parse_lams, help="fixed lambdas, e.g. 0,1,2,4,8 (sweep.lams)")
    ad = p.add_mutually_exclusive_group()
    ad.add_argument("--adaptive", dest="adaptive", action="store_true", default=None,
                    help="also run the adaptive-lambda variant")
    ad.add_argument("--no-adaptive", dest="adaptive", action="store_false",
                    help="do not run the adaptive-lambda variant")
    p.add_argument("--rules", type=_parse_rules, metavar="RULE,RULE",
                   help="adaptive λ rules, one variant each (sweep.rules), e.g. paper,scaled;"
                   " a user's rule as module:attribute")
    p.add_argument("--grid", action="append", type=_parse_axis, metavar="KEY=V1,V2",
                   help="one more grid axis (repeatable), replacing sweep.axes[KEY]: KEY a traced"
                   " hyperparameter of the learner (e.g. ddpg.actor_lr=1e-4,1e-3) or an"
                   " option of the prior (prior.KEY, e.g. prior.model_error=0,0.5,1: one"
                   " prior synthesized per value)")
    p.add_argument("--log", type=_parse_log, metavar="TRACKERS",
                   help="also log to experiment trackers, comma-separated: tensorboard, mlflow,"
                   " wandb (sweep.log; pip install .[trackers]); one run per variant and seed")
    p.add_argument("--episodes", type=int, help="episodes per run (sweep.episodes)")
    p.add_argument("--seed", type=int, help="base random seed (sweep.seed)")
    p.add_argument("--chunk-episodes", type=int, help="episodes per compiled call")
    p.add_argument("--checkpoint-every", type=int, metavar="K",
                   help="also checkpoint every K chunks (sweep.checkpoint_every; 0: by time only)")
    p.add_argument("--checkpoint-minutes", type=float, metavar="M",
                   help="checkpoint once M minutes have passed since the last one"
                   " (sweep.checkpoint_minutes, default 10; 0: by count only)")
    p.add_argument("--host-devices", type=int,
                   help="CPU: split into this many XLA devices (default: one per core)")
    p.add_argument("--out", type=Path, default=Path("runs/sweep"),
                   help="output directory (default: runs/sweep)")
    p.add_argument("--import", dest="imports", action="append", default=[], metavar="MODULE",
                   help="import MODULE before reading the config (repeatable), e.g. one that"
                   " calls envs_jax.register(...) so the config can name its env and priors")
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


def _version() -> str:
    from corerl_jax.runtime.version import __version__

    return __version__


def config_info(args: argparse.Namespace) -> int | None:
    """``--list-configs`` / ``--show-config``: print and return the exit status (None: run
    the sweep). Neither imports jax."""

    if args.list_configs:
        print(config_lib.packaged_listing(), end="")
        return 0
    if args.show_config:
        try:
            text, needs = config_lib.show_packaged(args.show_config)
        except ConfigError as e:
            print(f"error: {e}", file=sys.stderr)
            return 2
        print(text, end="")
        for need in needs:
            print(f"note: {args.show_config} needs {need}", file=sys.stderr)
        return 0
    return None


def start_distributed(args: argparse.Namespace) -> None:
    """``jax.distributed.initialize`` from the flags (None: JAX's own detection)."""
    import jax

    if not args.distributed:
        if args.coordinator or args.num_processes is not None or args.process_id is not None:
            raise ConfigError("--coordinator, --num-processes and --process-id need"
                              " --distributed")
        return
    jax.distributed.initialize(coordinator_address=args.coordinator,
                               num_processes=args.num_processes, process_id=args.process_id)


# The flags that replace a field of the config's ``sweep:`` section: argparse dest -> field.
# ``corerl_jax.run()`` takes the same names as keyword arguments (corerl_jax/api.py reads
# this table), so the CLI and the API cannot drift; tests/test_api.py checks the parser.
OVERRIDES = {
    "seeds": "seeds", "lams": "lams", "adaptive": "adaptive", "rules": "rules", "grid": "axes",
    "log": "log",
    "episodes": "episodes", "seed": "seed", "chunk_episodes": "chunk_episodes",
    "checkpoint_every": "checkpoint_every", "checkpoint_minutes": "checkpoint_minutes",
    "host_devices": "host_devices",
}


def apply_overrides(cfg, args: argparse.Namespace):
    """``cfg`` with the ``sweep:`` fields given on the command line replaced, re-validated."""

    s = cfg.sweep
    changes = {}
    for dest, field in OVERRIDES.items():
        value = getattr(args, dest, None)
        if value is None:
            continue
        if dest == "grid":  # more axes; values are checked (and typed) by config.validate
            value = {**s.axes, **dict(value)}
        changes[field] = value
    s = dataclasses.replace(s, **changes)
    return config_lib.validate(dataclasses.replace(cfg, sweep=s))


def check_out_dir(out: Path, *, resume: bool, overwrite: bool, created: bool = False) -> None:
    """Refuse an unusable output directory before anything long starts."""
    from corerl_jax.sweep import outdir

    if not created:
        make_out_dir(out)
    existing = [p.name for p in outdir.study_entries(out)]
    if existing and not (resume or overwrite):
        raise ConfigError(
            f"--out: {out} already holds {', '.join(existing)}; pass --resume to continue"
            " that sweep or --overwrite to replace it (results are never overwritten silently)"
        )


def make_out_dir(out: Path) -> None:
    """Create ``out`` and check that it is writable (``ConfigError`` naming why not)."""
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-probe-{os.getpid()}"  # processes may share --out
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"--out: {out} is not writable ({e.strerror or e})") from None


STOP_SIGNALS = ("SIGINT", "SIGTERM", "SIGUSR1")  # a cluster's preemption: SIGTERM, SIGUSR1
DISK_ERROR = 4  # exit status after a write failed (no space, quota, read-only)


def stop_handlers(stop: dict):
    """Handlers asking the sweep to stop after the chunk (a second signal aborts); a restorer."""
    def on_signal(signum, frame):
        if stop.get("signal"):  # a second signal: stop now
            raise KeyboardInterrupt
        stop["signal"] = signum
        name = signal.Signals(signum).name
        print(f"\n{name}: stopping after the current chunk, with a checkpoint"
              f" ({name} again to abort now)", file=sys.stderr, flush=True)

    names = [n for n in STOP_SIGNALS if hasattr(signal, n)]
    previous = {n: signal.signal(getattr(signal, n), on_signal) for n in names}

    def restore():
        for n, handler in previous.items():
            signal.signal(getattr(signal, n), handler)

    return restore


def import_modules(names: list[str]) -> None:
    """Import each ``--import`` module; one that fails is a one-line ConfigError."""
    import importlib

    for name in names:
        try:
            importlib.import_module(name)
        except Exception as e:  # the user's module: any error is reported in one line
            text = str(e).strip().splitlines()
            raise ConfigError(f"--import {name}: cannot import it ({type(e).__name__}:"
                              f" {text[0] if text else ''})") from None


def resume_command(argv: list[str]) -> str:
    """The command resuming ``argv``'s sweep (``--resume`` for ``--overwrite``), shell-quoted."""
    import shlex

    args = [a for a in argv if a not in ("--overwrite", "--resume")]
    return shlex.join(["python", "-m", "corerl_jax.sweep", *args, "--resume"])


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status.

    0: done; 2: a bad config, memory, disk, checkpoint or busy ``--out`` (before compiling);
    3: every run diverged; 4: a write failed; 128 + the signal's number after a stop (130
    SIGINT, 143 SIGTERM, 138 SIGUSR1). After 4 and a stop, ``--resume`` continues.
    """
    argv = sys.argv[1:] if argv is None else argv
    prepare_process(argv)
    parser = build_parser()
    args = parser.parse_args(argv)  # --help, --version and usage errors exit here
    if (status := config_info(args)) is not None:
        return status
    if args.config is None:
        parser.error("the config (a path or a packaged config's name) is required")
    import jax

    from corerl_jax import sweep
    from corerl_jax.outputs import stats
    from corerl_jax.runtime import checkpoint
    from corerl_jax.sweep import outdir
    from corerl_jax.sweep.outputs import summary_records, write_outputs
    from corerl_jax.sweep.runner import SHARD_DIR, SweepInterruptedError, as_disk_error

    stop: dict = {}
    created = not args.out.exists()  # removed again if a bad input stops us, still empty
    try:
        start_distributed(args)
        import_modules(args.imports)
        cfg = apply_overrides(config_lib.load(args.config), args)
        make_out_dir(args.out)
        with outdir.locked(args.out, jax.process_index(), "python -m corerl_jax.sweep "
                           + " ".join(argv)):
            check_out_dir(args.out, resume=args.resume, overwrite=args.overwrite,
                          created=True)
            restore_handlers = stop_handlers(stop)
            try:
                out = sweep.run(cfg, progress=not args.no_progress, out_dir=args.out,
                                resume=args.resume,
                                stop_requested=lambda: stop.get("signal", 0),
                                compile_cache=not args.no_compile_cache,
                                overwrite=args.overwrite)
            finally:
                restore_handlers()
            if out is None:  # --distributed, not process 0: its rows are in the shards
                print(f"process {jax.process_index()}: wrote {args.out / SHARD_DIR}")
                return 0
            try:
                paths = write_outputs(out, args.out, argv, figures=not args.no_figures)
            except OSError as e:  # the final checkpoint is written: --resume redoes these
                raise as_disk_error(e, "the sweep's outputs", args.out) from None
    except (ConfigError, MemoryError, checkpoint.ResumeError) as e:
        if created:
            with contextlib.suppress(OSError):  # only an empty folder this run made
                args.out.rmdir()
        print(f"error: {e}", file=sys.stderr)
        return 2
    except checkpoint.DiskError as e:
        print(f"error: {e.strerror}", file=sys.stderr)
        return DISK_ERROR
    except SweepInterruptedError as e:  # every process says how to resume (its own flags)
        if e.saved:
            print(f"{e}. Resume with:\n  {resume_command(argv)}", file=sys.stderr)
        else:
            print(f"{e}.", file=sys.stderr)
        # this process's signal, else the one another process got (its vote stopped us)
        return 128 + int(stop.get("signal") or e.signal or signal.SIGINT)
    print(stats.format_table(summary_records(out)), end="")  # = summary.csv
    print(f"{out.env_steps / out.run_seconds:,.0f} env steps/s over {out.run_seconds:.1f} s"
          f" (compile {out.compile_seconds:.1f} s); wrote:")
    for path in paths:
        print(f"  {path}")
    from corerl_jax.sweep import divergence

    if divergence.all_diverged(out.metrics):
        print("error: every run diverged (see the warnings above for what went non-finite"
              " first); no figures drawn", file=sys.stderr)
        return 3
    return 0
