"""The Python API: ``corerl_jax.run(config, **overrides) -> Results``, ``corerl_jax.load(out)``.

The CLI's sweep as a call that returns data: the same outputs in the same folder, read
back as pandas DataFrames. It may be called many times in one process (a notebook): the
compile-cache settings are scoped to the call (:func:`corerl_jax.compile_cache.scoped`),
and the only process-wide step, splitting the CPU into one XLA device per core as the CLI
does, happens once, and only if jax was not imported yet.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

# the CLI's names (python -m corerl_jax.sweep --help), as keyword arguments
OVERRIDES = ("seeds", "lams", "adaptive", "episodes", "seed", "chunk_episodes", "grid", "log")


@dataclasses.dataclass(frozen=True)
class Results:
    """A sweep's output folder, finished or running; each attribute reads the files anew.

    ``results`` and ``summary`` hold the values of results.csv and summary.csv (None
    before summary.csv is written, at the end); ``finished``: meta.json is there.
    """

    out_dir: Path

    @property
    def results(self):
        """results.csv as a DataFrame: one row per (axis point, variant, seed, episode)."""
        import pandas as pd

        from corerl_jax import results

        return pd.DataFrame(results.read_csv(self.out_dir / results.RESULTS_FILENAME))

    @property
    def summary(self):
        """summary.csv as a DataFrame (bootstrap intervals per cell), or None before it."""
        import pandas as pd

        from corerl_jax import stats

        path = self.out_dir / stats.SUMMARY_FILENAME
        return pd.read_csv(path, keep_default_na=False, na_values=[""]) if path.exists() else None

    def _json(self, name: str) -> dict | None:
        path = self.out_dir / name
        return json.loads(path.read_text()) if path.exists() else None

    @property
    def finished(self) -> bool:
        """Whether the sweep has finished (meta.json, written last, is there)."""
        return (self.out_dir / "meta.json").exists()

    @property
    def meta(self) -> dict | None:
        """meta.json (versions, device, timings), or None while the sweep runs."""
        return self._json("meta.json")

    @property
    def progress(self) -> dict | None:
        """progress.json: chunks and episodes done, env steps/s, ETA."""
        return self._json("progress.json")

    def plot(self, smooth: int | None = None) -> list[Path]:
        """Draw the figures into ``out_dir`` (also while the sweep runs); their paths."""
        from corerl_jax import plot

        return plot.plot_dir(self.out_dir, smooth=smooth)


def load(out_dir: str | os.PathLike) -> Results:
    """The :class:`Results` of the sweep in ``out_dir`` (finished or running)."""
    from corerl_jax import results

    out = Path(out_dir)
    if not (out / results.RESULTS_FILENAME).exists():
        raise FileNotFoundError(f"{out}: no results.csv (not a sweep's output folder, or no"
                                " chunk finished yet)")
    return Results(out)


def _config(config):
    from corerl_jax import config as config_lib

    if isinstance(config, config_lib.Config):
        return config_lib.validate(config)
    if isinstance(config, dict):
        return config_lib.from_dict(config)
    if isinstance(config, str | os.PathLike):
        return config_lib.load(config)
    raise TypeError(f"config: expected a path, a dict or a Config, got {type(config).__name__}")


def _namespace(overrides: dict[str, Any]) -> argparse.Namespace:
    """``overrides`` as the CLI's parsed flags (``cli.apply_overrides`` reads them)."""
    from corerl_jax.config import ConfigError

    unknown = sorted(set(overrides) - set(OVERRIDES))
    if unknown:
        raise ConfigError(f"run: unknown override(s) {unknown}; expected some of"
                          f" {list(OVERRIDES)}")
    args = dict.fromkeys(OVERRIDES)
    args["host_devices"] = None
    args.update(overrides)
    if isinstance(args["log"], str):
        args["log"] = tuple(x.strip() for x in args["log"].split(",") if x.strip())
    if args["lams"] is not None:
        args["lams"] = tuple(args["lams"])
    if isinstance(args["grid"], dict):  # {key: values}, as sweep.axes
        args["grid"] = [(k, list(v)) for k, v in args["grid"].items()]
    return argparse.Namespace(**args)


def run(config, *, out: str | os.PathLike | None = None, resume: bool = False,
        overwrite: bool = False, figures: bool = True, progress: bool = True,
        compile_cache: bool = True, log=print, **overrides) -> Results:
    """Run a sweep and write its outputs, as ``python -m corerl_jax.sweep`` does.

    Args:
      config: a YAML path, a packaged config's name (``"cartpole_ddpg_cpu"``; a path
        wins), a dict (the YAML's mapping) or a :class:`~corerl_jax.config.Config`.
      out: the output folder (default: a new temporary folder, kept).
      resume: continue the sweep in ``out`` from its newest checkpoint (``--resume``).
      overwrite: replace the results already in ``out`` (``--overwrite``).
      figures: draw the PNG figures (``--no-figures``: False).
      progress: show a progress bar (``--no-progress``: False).
      compile_cache: use the persistent XLA cache (``--no-compile-cache``: False).
      log: where the sweep's messages go (a function of one string).
      **overrides: the CLI's names: ``seeds``, ``lams`` (a sequence), ``adaptive``,
        ``episodes``, ``seed``, ``chunk_episodes``, ``grid`` (``{key: values}``) and ``log``
        (``"tensorboard,mlflow"`` or a sequence).

    Raises:
      ConfigError: a bad config or override, or an output folder that holds a sweep
        (pass ``resume`` or ``overwrite``), before anything compiles.
    """
    from corerl_jax import cli

    if "jax" not in sys.modules:  # as the CLI: one XLA:CPU device per core
        cli.prepare_process([])
    from corerl_jax import compile_cache as compile_cache_lib
    from corerl_jax import sweep
    from corerl_jax.sweep import outdir
    from corerl_jax.sweep.outputs import write_outputs

    cfg = cli.apply_overrides(_config(config), _namespace(overrides))
    out_dir = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="corerl_jax-"))
    cli.make_out_dir(out_dir)
    # the CLI's lock: no second sweep (another call, another process) in the same folder
    with outdir.locked(out_dir, 0, "corerl_jax.run"), compile_cache_lib.scoped(compile_cache):
        cli.check_out_dir(out_dir, resume=resume, overwrite=overwrite, created=True)
        output = sweep.run(cfg, progress=progress, log=log, out_dir=out_dir, resume=resume,
                           compile_cache=compile_cache, overwrite=overwrite)
        write_outputs(output, out_dir, figures=figures)
    return Results(out_dir)
