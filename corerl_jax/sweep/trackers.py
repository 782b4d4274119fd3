"""Experiment trackers: TensorBoard, MLflow and W&B behind one small writer interface.

One tracker run per (axis point, variant, seed), metrics at ``step = episode`` and the
summary as ``summary/<name>``. ``trackers.json`` records what each backend got, so a
resume appends to the same runs, no point twice. A backend is imported only when named.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import time
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax.config import ConfigError
from corerl_jax.sweep import delivery

STATE_FILE = "trackers.json"
TB_DIR, MLFLOW_DB, WANDB_DIR = "tensorboard", "mlflow.db", "wandb"


def _need(module: str, backend: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError:
        raise ConfigError(f"sweep.log: {backend} needs the package {module.split('.')[0]!r},"
                          " not installed (pip install 'corerl-jax[trackers]')") from None


class Writer(Protocol):
    """One backend. ``open`` returns what resuming needs (JSON), given what it returned."""

    def open(self, runs: list[dict], state: dict | None) -> dict:
        """Start (or, given ``state``, reopen) one run per spec of :func:`run_specs`."""

    def log(self, i: int, metrics: dict[str, np.ndarray], first_episode: int) -> None:
        """Run ``i``'s metrics ``name -> [n]`` at steps ``first_episode..``."""

    def summary(self, i: int, values: dict[str, float], step: int) -> None:
        """Run ``i``'s summary ``summary/<name>`` at the last step."""

    def close(self, status: str) -> None:
        """Flush and end every run: ``FINISHED``, ``KILLED`` (stopped) or ``FAILED``."""


class TensorBoard:
    """One event folder per run (tensorboardX), scalars per episode, hparams."""

    def __init__(self, out_dir: Path):
        self.root = Path(out_dir) / TB_DIR
        self.writers: list = []

    def open(self, runs, state):
        """:meth:`Writer.open`."""
        tbx = _need("tensorboardX", "tensorboard")
        # NaN is a value here (an episode without evaluation), not a problem to warn of
        logging.getLogger("tensorboardX.x2num").setLevel(logging.ERROR)
        from tensorboardX.summary import hparams

        # one event file per session (a resume adds one): named to the nanosecond, as two
        # sessions within a second would otherwise write the same file
        suffix = f".{time.time_ns()}"
        self.writers = [tbx.SummaryWriter(str(self.root / r["name"]), flush_secs=3600,
                                          filename_suffix=suffix) for r in runs]
        if state is None:  # the hparams once per run; a resumed run has them
            for w, r in zip(self.writers, runs, strict=True):
                for s in hparams(r["params"], {f"summary/{k}": math.nan for k in r["summary"]}):
                    w._get_file_writer().add_summary(s)
        return {}

    def log(self, i, metrics, first_episode):
        """:meth:`Writer.log`."""
        w = self.writers[i]
        for name, values in metrics.items():
            for j, v in enumerate(values.tolist()):
                w.add_scalar(name, v, first_episode + j)
        w.flush()

    def summary(self, i, values, step):
        """:meth:`Writer.summary`."""
        for name, v in values.items():
            self.writers[i].add_scalar(f"summary/{name}", v, step)

    def close(self, status):
        """:meth:`Writer.close`."""
        for w in self.writers:
            w.close()


class MLflow:
    """One MLflow run per sweep run, through ``MlflowClient`` (no global active run)."""

    def __init__(self, out_dir: Path):
        self.uri = mlflow_uri(out_dir)
        self.client, self.ids = None, []

    def open(self, runs, state):
        """:meth:`Writer.open`."""
        tracking = _need("mlflow.tracking", "mlflow")
        from mlflow.entities import Param

        self.client = tracking.MlflowClient(tracking_uri=self.uri)
        if state is not None:  # resumed: running again
            self.ids = state["run_ids"]
            for run_id in self.ids:
                self.client.update_run(run_id, status="RUNNING")
            return state
        name = os.environ.get("MLFLOW_EXPERIMENT_NAME", "corerl_jax")
        exp = self.client.get_experiment_by_name(name)
        exp_id = exp.experiment_id if exp else self.client.create_experiment(name)
        for r in runs:
            run = self.client.create_run(exp_id, run_name=r["name"])
            params = [Param(k, str(v)[:6000]) for k, v in r["params"].items()]
            for b in range(0, len(params), 100):  # MLflow takes at most 100 params a batch
                self.client.log_batch(run.info.run_id, params=params[b:b + 100])
            self.ids.append(run.info.run_id)
        return {"run_ids": self.ids}

    def _metrics(self, i, points):
        from mlflow.entities import Metric

        stamp = int(time.time() * 1000)
        ms = [Metric(k, v, stamp, step) for k, v, step in points]
        for b in range(0, len(ms), 1000):
            self.client.log_batch(self.ids[i], metrics=ms[b:b + 1000])

    def log(self, i, metrics, first_episode):
        """:meth:`Writer.log`."""
        self._metrics(i, [(k, v, first_episode + j) for k, values in metrics.items()
                          for j, v in enumerate(values.tolist())])

    def summary(self, i, values, step):
        """:meth:`Writer.summary`."""
        self._metrics(i, [(f"summary/{k}", v, step) for k, v in values.items()])

    def close(self, status):
        """:meth:`Writer.close`."""
        for run_id in self.ids:
            self.client.set_terminated(run_id, status=status)


def mlflow_uri(out_dir: Path) -> str:
    """``$MLFLOW_TRACKING_URI``, else the sqlite store ``OUT/mlflow.db``."""
    return (os.environ.get("MLFLOW_TRACKING_URI")
            or f"sqlite:///{(Path(out_dir) / MLFLOW_DB).resolve()}")


class WandB:
    """One W&B run per sweep run, offline unless ``$WANDB_MODE`` says otherwise."""

    def __init__(self, out_dir: Path):
        self.dir, self.runs = Path(out_dir), []

    def open(self, runs, state):
        """:meth:`Writer.open`."""
        wandb = _need("wandb", "wandb")
        group = (state or {}).get("group") or f"sweep-{os.urandom(4).hex()}"
        self.dir.joinpath(WANDB_DIR).mkdir(parents=True, exist_ok=True)
        for i, r in enumerate(runs):
            self.runs.append(wandb.init(
                project=os.environ.get("WANDB_PROJECT", "corerl_jax"), group=group,
                name=r["name"], id=f"{group}-{i}", config=r["params"], dir=str(self.dir),
                mode=os.environ.get("WANDB_MODE", "offline"), resume="allow",
                reinit="create_new", settings=wandb.Settings(silent=True)))
        return {"group": group}

    def log(self, i, metrics, first_episode):
        """:meth:`Writer.log`."""
        n = len(next(iter(metrics.values())))
        for j in range(n):
            self.runs[i].log({k: float(v[j]) for k, v in metrics.items()},
                             step=first_episode + j)

    def summary(self, i, values, step):
        """:meth:`Writer.summary`."""
        self.runs[i].summary.update({f"summary/{k}": v for k, v in values.items()})

    def close(self, status):
        """:meth:`Writer.close`."""
        for run in self.runs:
            run.finish(exit_code=0 if status == "FINISHED" else 1)


BACKENDS = {"tensorboard": TensorBoard, "mlflow": MLflow, "wandb": WandB}
assert tuple(BACKENDS) == config_lib.TRACKERS


def _flat(d: dict, prefix: str) -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v if isinstance(v, int | float | str | bool) else str(v)
    return out


def run_specs(cfg, plan) -> list[dict]:
    """One ``{name, params, cell, seed}`` per run, in the grid's order (cell-major)."""
    config = _flat(config_lib.to_dict(cfg), "config.")
    specs = []
    for point in plan.points:
        for v in plan.variants:
            for s in range(cfg.sweep.seeds):
                where = grid_lib.point_label(point)
                params = {"variant": v.name, "lam_mode": v.lam_mode,
                          "lam": v.lam if v.is_fixed else "adaptive",
                          "lam_max": v.lam_max, "seed": s, **point, **config}
                specs.append({"name": "_".join(x for x in (where, v.name, f"seed{s}") if x)
                              .replace("/", "-").replace(" ", ""),
                              "params": params, "point": point, "variant": v.name,
                              "summary": SUMMARY_NAMES})
    return specs


SUMMARY_NAMES = [f"{s}{t}" for s in ("final_mean", "final_iqm", "poi_vs_lam0", "poi_vs_prior")
                 for t in ("", "_low", "_high")] + ["recommended_lam"]


class Trackers:
    """Every backend of ``sweep.log`` (one :class:`~.delivery.Channel` each), fed each chunk."""

    def __init__(self, cfg, plan, out_dir: Path, *, resume: bool, log=print):
        self.out_dir, self.seeds, self.log = Path(out_dir), cfg.sweep.seeds, log
        self.n_ep = cfg.sweep.episodes
        self.specs = run_specs(cfg, plan)
        path = self.out_dir / STATE_FILE
        saved = json.loads(path.read_text()) if resume and path.exists() else None
        if saved is None:  # a fresh sweep: no points of an earlier one in our own files
            for name in (STATE_FILE, TB_DIR, WANDB_DIR, MLFLOW_DB):
                p = self.out_dir / name
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        states, logged = saved_progress(saved)
        # a backend dropped on this resume keeps its record, for a later resume that adds it
        self.kept = {n: (states[n], logged[n]) for n in states if n not in cfg.sweep.log}
        self.channels: dict[str, delivery.Channel] = {}
        self.writers = {name: BACKENDS[name](self.out_dir) for name in cfg.sweep.log}
        if any(n != "tensorboard" for n in cfg.sweep.log):
            quick_http_failures()
        for name in cfg.sweep.log:
            _need(MODULES[name], name)  # a missing library: an error here, not a warning
            ch = delivery.Channel(name, background=name != "tensorboard",
                                  logged=logged.get(name, 0) if name in states else 0, log=log)
            ch.open(self.writers[name].open, self.specs, states.get(name))
            self.channels[name] = ch
        self._save()

    def _save(self) -> None:
        from corerl_jax.runtime import atomic

        states = {n: s for n, (s, _) in self.kept.items()}
        logged = {n: k for n, (_, k) in self.kept.items()}
        for name, ch in self.channels.items():
            if ch.state is not None:  # not opened (yet): a resume opens it anew
                states[name], logged[name] = ch.state, ch.logged
        text = json.dumps({"logged": logged, "backends": states})
        atomic.atomic_write(self.out_dir / STATE_FILE, lambda f: f.write(text))

    def log_episodes(self, metrics: dict[str, np.ndarray], first_episode: int) -> None:
        """Log the episodes of ``metrics [K * V, S, n]`` that each backend has not had."""
        scalars = {k: v for k, v in metrics.items() if v.ndim == 3}
        n = next(iter(scalars.values())).shape[-1]
        for name, ch in self.channels.items():
            skip = max(0, ch.submitted - first_episode)
            if skip >= n:
                continue
            writer = self.writers[name]
            for i in range(len(self.specs)):
                cell, s = divmod(i, self.seeds)
                per_run = {k: v[cell, s, skip:].astype(np.float64) for k, v in scalars.items()}
                ch.call(writer.log, i, per_run, first_episode + skip,
                        points=len(per_run) * (n - skip))
            ch.mark(first_episode + n)
        self._save()

    def finish(self, records: list[dict]) -> None:
        """Log each run's cell summary and its point's recommended λ; close every run."""
        from corerl_jax.outputs import stats

        best = stats.recommend(records)
        summaries = []
        for spec in self.specs:
            point, label = spec["point"], spec["variant"]
            rec = next((r for r in records if r["variant"] == label
                        and all(r.get(k) == x for k, x in point.items())), {})
            rec_lam = next((b["lam"] for b in best
                            if all(b.get(k) == x for k, x in point.items())), math.nan)
            values = {k: float(rec.get(k, math.nan)) for k in SUMMARY_NAMES[:-1]}
            values["recommended_lam"] = float(rec_lam)
            summaries.append(values)
        for name, ch in self.channels.items():
            ch.call(_summaries, self.writers[name], summaries, self.n_ep - 1,
                    points=len(summaries) * len(SUMMARY_NAMES), always=True)
        self.close("FINISHED")

    def close(self, status: str = "KILLED", wait: bool = True) -> None:
        """End every backend's runs as ``status`` and say how many points each did not get."""
        for name, ch in self.channels.items():
            ch.call(self.writers[name].close, status, always=True)
        for ch in self.channels.values():
            line = ch.report(ch.close(wait))
            if line:
                self.log(line)
        self._save()
        self.channels = {}


def _summaries(writer, summaries: list[dict], step: int) -> None:
    for i, values in enumerate(summaries):
        writer.summary(i, values, step)


def saved_progress(saved: dict | None) -> tuple[dict, dict]:
    """``(states, logged)`` per backend of a trackers.json."""
    if not saved:
        return {}, {}
    states, logged = saved.get("backends", {}), saved.get("logged", 0)
    if not isinstance(logged, dict):
        logged = dict.fromkeys(states, int(logged))
    return states, {n: int(logged.get(n, 0)) for n in states}


HTTP_DEFAULTS = {"MLFLOW_HTTP_REQUEST_MAX_RETRIES": "2", "MLFLOW_HTTP_REQUEST_TIMEOUT": "10",
                 "MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR": "1"}


def quick_http_failures() -> None:
    """MLflow's HTTP retries bounded (about 30 s a call) unless set in the environment."""
    for k, v in HTTP_DEFAULTS.items():
        os.environ.setdefault(k, v)


MODULES = {"tensorboard": "tensorboardX", "mlflow": "mlflow", "wandb": "wandb"}


def check_installed(names) -> None:
    """The one-line error for a named backend that is not installed, without importing it."""
    import importlib.util

    for name in names:
        if importlib.util.find_spec(MODULES[name]) is None:
            _need(MODULES[name], name)


def open_trackers(cfg, plan, out_dir: Path | None, *, resume: bool,
                  log=print) -> Trackers | None:
    """The sweep's :class:`Trackers`, or None without ``sweep.log`` or an output folder."""
    if not cfg.sweep.log:
        return None
    if out_dir is None:
        raise ConfigError("sweep.log: the trackers need an output folder (--out)")
    return Trackers(cfg, plan, out_dir, resume=resume, log=log)
