"""The Python API: ``corerl_jax.run(config, **overrides) -> Results``, ``corerl_jax.load(out)``.

The CLI's sweep as a call, its outputs read back as pandas DataFrames. It may run many
times in one process: compile-cache settings are scoped to the call, and the one
process-wide step (one XLA:CPU device per core) happens only if jax is not imported yet.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import inspect
import json
import os
import re
import sys
import warnings
from pathlib import Path
from typing import Any

from corerl_jax import cli

# the CLI's override flags (python -m corerl_jax.sweep --help), as keyword arguments
OVERRIDES = tuple(cli.OVERRIDES)
# How run() spells what the CLI's messages call a flag: switches as ``name=True``, value
# flags as ``name=`` (``name`` before a colon); see :func:`respell`.
SPELLING = {
    **{"--" + name.replace("_", "-"): name for name in OVERRIDES},
    "--adaptive": "adaptive=True", "--no-adaptive": "adaptive=False", "--out": "out",
    "--resume": "resume=True", "--overwrite": "overwrite=True",
    "--no-figures": "figures=False", "--no-progress": "progress=False",
    "--no-compile-cache": "compile_cache=False",
}
RUNS_DIR = Path("runs")  # run()'s default output folders: runs/<config name>/


@dataclasses.dataclass(frozen=True)
class Results:
    """A sweep's output folder, finished or running; each attribute reads the files anew."""

    out_dir: Path
    _export: Any = dataclasses.field(default=None, repr=False, compare=False)

    @property
    def results(self):
        """results.csv as a DataFrame: one row per (axis point, variant, seed, episode)."""
        import pandas as pd

        from corerl_jax.outputs import results

        return pd.DataFrame(results.read_csv(self.out_dir / results.RESULTS_FILENAME))

    @property
    def summary(self):
        """summary.csv as a DataFrame (bootstrap intervals per cell), or None before the end."""
        import pandas as pd

        from corerl_jax.outputs import stats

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

    def policy(self, variant: str, seed: int, point: int | None = None):
        """Run ``(variant, seed)``'s final deterministic CORE-RL policy, a jitted
        ``obs -> action`` (:class:`corerl_jax.policies.Policy`); ``point``: the axis
        point's index in a sweep with axes. ValueError names the variants and seeds there
        are; FileNotFoundError an output without exported policies."""
        from corerl_jax.policies import Export

        if self._export is None or self._export.out_dir != self.out_dir:
            object.__setattr__(self, "_export", Export(self.out_dir))
        return self._export.policy(variant, seed, point)

    @property
    def policies(self) -> list[dict] | None:
        """The exported runs (variant, seed, axis point, λ, diverged), None without any."""
        from corerl_jax.policies import POLICIES_META

        data = self._json(POLICIES_META)
        return None if data is None else data["runs"]

    def plot(self, smooth: int | None = None) -> list[Path]:
        """Draw the figures into ``out_dir`` (also while the sweep runs); their paths."""
        from corerl_jax.outputs import plot

        return plot.plot_dir(self.out_dir, smooth=smooth)


def load(out_dir: str | os.PathLike) -> Results:
    """The :class:`Results` of the sweep in ``out_dir`` (finished or running)."""
    from corerl_jax.outputs import results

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


def respell(text: str, spelling: dict[str, str] = SPELLING) -> str:
    """``text`` with each CLI flag respelled as a keyword: ``--resume`` -> ``resume=True``."""

    def word(m: re.Match) -> str:
        name = spelling.get(m.group(0))
        if name is None:
            return m.group(0)
        return name if "=" in name or text.startswith(":", m.end()) else name + "="

    return re.sub(r"(?<![\w-])--[a-z][a-z-]*[a-z](?![\w-])", word, text)


def _respelled(e: BaseException) -> None:
    if isinstance(e, OSError):
        if isinstance(e.strerror, str) and len(e.args) == 2:
            e.strerror = respell(e.strerror)
            e.args = (e.args[0], e.strerror)
    else:
        e.args = tuple(respell(a) if isinstance(a, str) else a for a in e.args)


def _namespace(overrides: dict[str, Any]) -> argparse.Namespace:
    from corerl_jax.config import ConfigError

    unknown = sorted(set(overrides) - set(OVERRIDES))
    if unknown:
        raise ConfigError(f"run: unknown override(s) {unknown}; expected some of"
                          f" {list(OVERRIDES)}")
    args = dict.fromkeys(OVERRIDES)
    args.update(overrides)
    if isinstance(args["log"], str):  # "tensorboard,mlflow", as --log
        args["log"] = cli._parse_log(args["log"])
    if isinstance(args["rules"], str):  # "paper,scaled", as --rules
        args["rules"] = cli._parse_rules(args["rules"])
    for name in ("lams", "log", "rules"):
        if args[name] is not None and not isinstance(args[name], str):
            args[name] = tuple(args[name])
    if isinstance(args["grid"], dict):  # {key: values}, as sweep.axes
        args["grid"] = [(k, list(v)) for k, v in args["grid"].items()]
    return argparse.Namespace(**args)


def _print_fn(print_fn, overrides: dict) -> Any:
    """The message callback; a callable ``log=`` is a deprecated alias (``log=`` is trackers)."""
    log = overrides.get("log")
    if callable(log):
        warnings.warn("run(log=<callable>) is deprecated: pass print_fn= for the messages;"
                      " log= names the trackers, as --log ('tensorboard,mlflow' or a list)",
                      DeprecationWarning, stacklevel=3)
        del overrides["log"]
        return log
    return print_fn


def default_out(config, cfg) -> Path:
    """run()'s folder without ``out=``: ``runs/<yaml stem>`` (or ``<env>_<algo>``), every call."""
    if isinstance(config, str | os.PathLike):
        name = Path(config).stem
    else:
        name = f"{cfg.env.name.rpartition(':')[2].rpartition('.')[2]}_{cfg.algo}"
    return RUNS_DIR / (re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "sweep")


def _host_devices(n, config) -> None:
    if "jax" not in sys.modules:
        cli.prepare_process(["--host-devices", str(n)] if isinstance(n, int) else [], config)


def _check_host_devices(n: int | None) -> None:
    """A ``host_devices`` this process can no longer have is a ConfigError naming it."""
    from corerl_jax.config import ConfigError

    if not n:
        return
    import jax

    if jax.default_backend() == "cpu" and jax.local_device_count() != n:
        raise ConfigError(f"host_devices={n}: this process already has"
                          f" {jax.local_device_count()} CPU device(s), set once, before jax"
                          " is first imported: pass host_devices to the first run() of the"
                          " process, or set XLA_FLAGS=--xla_force_host_platform_device_"
                          f"count={n} before importing jax")


def _missing_parents(path: Path) -> list[Path]:
    out = []
    while not path.exists() and path != path.parent:
        out.append(path)
        path = path.parent
    return out


def run(config, *, out: str | os.PathLike | None = None, resume: bool = False,
        overwrite: bool = False, figures: bool = True, progress: bool = True,
        compile_cache: bool = True, print_fn=print, **overrides) -> Results:
    """Run a sweep and write its outputs, as ``python -m corerl_jax.sweep`` does.

    Args:
      config: a YAML path, a packaged config's name (``"cartpole_ddpg_cpu"``; a path
        wins), a dict (the YAML's mapping) or a :class:`~corerl_jax.config.Config`.
      out: the output folder; default ``runs/<name>`` under the current folder (``<name>``:
        the config's name or YAML stem, else ``<env>_<algo>``), the same folder on every
        call, so a second call there needs ``resume`` or ``overwrite``, as the CLI.
      resume: continue the sweep in ``out`` from its newest checkpoint.
      overwrite: replace the study already in ``out``.
      figures: draw the PNG figures.
      progress: show a progress bar.
      compile_cache: use the persistent XLA cache and the program cache.
      print_fn: called with each message line (default ``print``).
      **overrides: every override flag of the CLI (``cli.OVERRIDES``): ``seeds``, ``lams``
        (a sequence), ``adaptive``, ``rules`` (``"paper,scaled"`` or a sequence), ``grid``
        (``{key: values}``), ``log`` (trackers,
        ``"tensorboard,mlflow"`` or a sequence), ``episodes``, ``seed``,
        ``chunk_episodes``, ``checkpoint_every``, ``checkpoint_minutes`` and
        ``host_devices`` (CPU: set once per process, before jax is first imported).

    Raises:
      ConfigError: a bad config or override, or an output folder that holds a sweep
        (pass ``resume=True`` or ``overwrite=True``), before anything compiles; errors
        name the keyword (``resume=True``), not the CLI's flag. A folder this call
        created is removed again if a bad input leaves it empty.
    """
    print_fn = _print_fn(print_fn, overrides)
    try:
        return _run(config, out, resume=resume, overwrite=overwrite, figures=figures,
                    progress=progress, compile_cache=compile_cache, print_fn=print_fn,
                    overrides=overrides)
    except Exception as e:
        from corerl_jax.config import ConfigError
        from corerl_jax.runtime import checkpoint

        if isinstance(e, ConfigError | checkpoint.ResumeError | checkpoint.DiskError):
            _respelled(e)  # in place: the same exception, type and traceback
        raise


def _run(config, out, *, resume, overwrite, figures, progress, compile_cache, print_fn,
         overrides) -> Results:
    from corerl_jax.runtime import compile_cache as compile_cache_lib

    _host_devices(overrides.get("host_devices"), config)  # before anything imports jax
    cfg = cli.apply_overrides(_config(config), _namespace(overrides))
    _check_host_devices(cfg.sweep.host_devices)
    from corerl_jax import sweep
    from corerl_jax.sweep import outdir
    from corerl_jax.sweep.outputs import write_outputs

    out_dir = Path(out) if out is not None else default_out(config, cfg)
    made = _missing_parents(out_dir.absolute())
    try:
        cli.make_out_dir(out_dir)
        # the CLI's lock: no second sweep (another call, another process) in the folder
        with (outdir.locked(out_dir, 0, "corerl_jax.run"),
              compile_cache_lib.scoped(compile_cache)):
            cli.check_out_dir(out_dir, resume=resume, overwrite=overwrite, created=True)
            output = sweep.run(cfg, progress=progress, log=print_fn, out_dir=out_dir,
                               resume=resume, compile_cache=compile_cache,
                               overwrite=overwrite)
            write_outputs(output, out_dir, figures=figures)
    except BaseException:
        for path in made:  # only the empty folders this call made
            with contextlib.suppress(OSError):
                path.rmdir()
        raise
    return Results(out_dir)


def _signature():
    sig = inspect.signature(run)
    params = [p for p in sig.parameters.values() if p.kind is not p.VAR_KEYWORD]
    params += [inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=None)
               for name in OVERRIDES]
    return sig.replace(parameters=params)


run.__signature__ = _signature()
