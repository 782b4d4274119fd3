"""Before anything compiles: can each tracker of ``sweep.log`` take the sweep's points?

A tracker that cannot is a one-line ``ConfigError`` here rather than a failure after the
compile: a silent MLflow server, an MLflow file store (MLflow 3 refuses one), an
unwritable sqlite file or TensorBoard folder. W&B is not probed.
"""

from __future__ import annotations

import contextlib
import http.client
import os
import urllib.error
import urllib.request
from pathlib import Path
from urllib.parse import urlparse

from corerl_jax.config import ConfigError
from corerl_jax.sweep import trackers

PROBE_SECONDS = 10.0


def check_trackers(cfg, out_dir: Path | None) -> None:
    """:func:`preflight` on process 0, its verdict broadcast so that none compiles alone."""
    if not cfg.sweep.log:
        return
    import jax

    error = None
    if jax.process_index() == 0:
        try:
            preflight(cfg, out_dir)
        except ConfigError as e:
            error = e
    if jax.process_count() > 1:
        import numpy as np
        from jax.experimental import multihost_utils

        bad = multihost_utils.broadcast_one_to_all(np.int32(error is not None))
        if bad and error is None:
            raise ConfigError("sweep.log: process 0 cannot use its trackers (its own error"
                              " line says why)")
    if error is not None:
        raise error


def preflight(cfg, out_dir: Path | None) -> None:
    """``ConfigError`` naming the first tracker of ``cfg.sweep.log`` that cannot work."""
    if out_dir is None:
        raise ConfigError("sweep.log: the trackers need an output folder (--out)")
    out_dir = Path(out_dir)
    if "tensorboard" in cfg.sweep.log:
        check_writable(out_dir / trackers.TB_DIR, "tensorboard")
    if "mlflow" in cfg.sweep.log:
        check_mlflow(trackers.mlflow_uri(out_dir))


def check_writable(folder: Path, backend: str) -> None:
    """``folder`` takes a file, and so does each folder already in it. Folders made for
    the probe are removed again: a refused sweep (a bad resume, say) leaves nothing."""
    probe = folder / f".write-probe-{os.getpid()}"
    made = [p for p in (folder, *folder.parents) if not p.exists()]
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe.write_text("")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"sweep.log: {backend} cannot write to {folder}"
                          f" ({e.strerror or e})") from None
    finally:
        for p in made:  # deepest first
            with contextlib.suppress(OSError):
                p.rmdir()
    for sub in folder.iterdir() if folder.is_dir() else ():
        if sub.is_dir() and not os.access(sub, os.W_OK | os.X_OK):
            raise ConfigError(f"sweep.log: {backend} cannot write to {sub} (permission"
                              " denied)")


def check_mlflow(uri: str) -> None:
    """The tracking URI's store answers (a server) or can be written (a local file)."""
    scheme = urlparse(uri).scheme.lower()
    where = f"MLflow's tracking URI {uri}"
    if scheme in ("", "file") or len(scheme) == 1:  # a path (a drive letter on Windows)
        allowed = os.environ.get("MLFLOW_ALLOW_FILE_STORE", "").lower() in ("1", "true")
        if not allowed:
            raise ConfigError(
                f"sweep.log: mlflow: {where} is a file store, which MLflow 3 refuses; use"
                " sqlite:///PATH/mlflow.db (or unset MLFLOW_TRACKING_URI for OUT/mlflow.db)"
                " or set MLFLOW_ALLOW_FILE_STORE=true")
    elif scheme == "sqlite":
        path = Path(uri[len("sqlite:///"):])
        if path.exists() and not os.access(path, os.W_OK):
            raise ConfigError(f"sweep.log: mlflow cannot write to {path} (permission denied)")
        check_writable(path.parent, "mlflow")
    elif scheme in ("http", "https"):
        probe_server(uri.rstrip("/") + "/health", where)


def probe_server(url: str, where: str, timeout: float | None = None) -> None:
    """Any HTTP answer from ``url`` within ``timeout`` s will do; none is a ``ConfigError``."""
    timeout = PROBE_SECONDS if timeout is None else timeout
    try:
        with urllib.request.urlopen(url, timeout=timeout):
            pass
    except urllib.error.HTTPError:
        return  # it answered
    except (urllib.error.URLError, OSError, http.client.HTTPException) as e:
        reason = getattr(e, "reason", e)
        text = ("no answer within" f" {timeout:g} s" if isinstance(reason, TimeoutError)
                or "timed out" in str(reason) else f"{reason}")
        raise ConfigError(f"sweep.log: mlflow: {where} does not answer ({text}); start the"
                          " server, point MLFLOW_TRACKING_URI at one that runs, or drop"
                          " mlflow from --log") from None
