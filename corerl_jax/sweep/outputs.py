"""A sweep's files: results.csv, summary.csv, config.json, meta.json, probes.npz, the
exported policies (policies.msgpack, policies.json), figures."""

from __future__ import annotations

import json
import os
import platform
import subprocess
from pathlib import Path

import jax
import numpy as np

from corerl_jax import config as config_lib
from corerl_jax.runtime import version as version_lib
from corerl_jax.sweep import outdir
from corerl_jax.sweep.rows import result_columns
from corerl_jax.sweep.runner import SweepOutput

OUTPUT_FILES = outdir.STUDY_FILES  # what a study owns in its folder: one list


def summary_records(out: SweepOutput) -> list[dict]:
    """:func:`corerl_jax.outputs.stats.cell_summary` of ``out``, computed once (bootstraps)."""
    if getattr(out, "_summary", None) is None:
        from corerl_jax.outputs import stats

        out._summary = stats.cell_summary(result_columns(out))
    return out._summary


def _git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        res = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=5, check=False)
        return res.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _plain(x):
    """JSON for what ``json`` does not know: NumPy scalars and arrays."""
    return x.tolist() if hasattr(x, "tolist") else str(x)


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
        "corerl_jax_version": version_lib.__version__,  # also with no git checkout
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
        # per data file: windows kept and dropped (with why), truncated rows, NaN cells
        "data_report": out.data_report,
    }


def write_outputs(out: SweepOutput, out_dir: Path, argv: list[str] | None = None,
                  figures: bool = True) -> list[Path]:
    """Write results.csv, summary.csv, config.json, meta.json, probes.npz, the policies
    (:mod:`corerl_jax.sweep.export`) and the figures.

    Diverged runs are left out of the summary and figures; with every run diverged, the
    figures are skipped. Returns the paths written.
    """
    from corerl_jax.outputs import results
    from corerl_jax.runtime import atomic

    out_dir.mkdir(parents=True, exist_ok=True)
    results.write_csv(out_dir / "results.csv", result_columns(out))
    config_text = json.dumps(config_lib.to_dict(out.cfg), indent=2)
    meta_text = json.dumps(meta(out, argv), indent=2, default=_plain)
    atomic.atomic_write(out_dir / "config.json", lambda f: f.write(config_text))
    probes = atomic.atomic_write(out_dir / "probes.npz", lambda f: np.savez_compressed(
        f, probe_u_mix=out.metrics["probe_u_mix"], probe_states=out.probe_states,
        variants=np.array([v.name for _ in out.points for v in out.variants]),
        lam=np.array([v.lam for _ in out.points for v in out.variants]),
        **{k: np.array([p[k] for p in out.points for _ in out.variants])
           for k in out.points[0]}), binary=True)
    paths = [out_dir / "results.csv", out_dir / "config.json", out_dir / "meta.json", probes]
    if out.policies is not None:  # each run's final policy, to act without the sweep
        from corerl_jax.sweep import export

        paths += export.write(out_dir, out.policies, out.cfg, out.variants, out.points,
                              out.metrics, out.env)
    from corerl_jax.outputs import stats

    records = summary_records(out)
    paths.append(stats.write_summary(out_dir / stats.SUMMARY_FILENAME, records))
    if out.live is not None:
        out.live.finish(records)  # the trackers' summary
    from corerl_jax.sweep import divergence

    if figures and not divergence.all_diverged(out.metrics):  # else nothing to draw
        from corerl_jax.outputs import plot

        paths += plot.plot_dir(out_dir)
    # last: a meta.json marks a finished sweep (corerl_jax.load; the live files before it)
    atomic.atomic_write(out_dir / "meta.json", lambda f: f.write(meta_text))
    return paths
