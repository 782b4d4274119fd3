"""The output folder: what a study owns in it, one sweep at a time (a lock), free disk.

``--overwrite`` removes all of :data:`STUDY_FILES` first, so no file of the old study
stays beside the new one's. The lock is a ``flock``, which the OS drops when its process
dies, so a killed sweep's lock is stale by construction.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import socket
from pathlib import Path

from corerl_jax.config import ConfigError

# Markers of a finished study first (meta.json, summary.csv), so that a clean start cut
# short leaves no folder that reads as the old study finished. The names are those the
# sweep's writers use (tests/test_cli.py checks that they match).
POLICIES_FILE, POLICIES_META = "policies.msgpack", "policies.json"  # sweep/export.py
STUDY_FILES = ("meta.json", "summary.csv", "results.csv", "config.json", "probes.npz",
               POLICIES_FILE, POLICIES_META,
               "progress.json", "trackers.json", "mlflow.db", "tensorboard", "wandb",
               "checkpoints", "shards")
STUDY_PATTERNS = ("mlflow.db-*",  # SQLite's journal beside mlflow.db
                  # the figures (plot.plot_dir, plot_axes)
                  "improvement*.png", "lambda_tradeoff*.png", "lambda.png",
                  "variance_scaling.png", "stability.png", "axis_*.png", "heatmap_*.png",
                  # an atomic write cut short (atomic.atomic_write's temporary file)
                  *(f".{name}.*.tmp" for name in STUDY_FILES))


def study_entries(out_dir: Path) -> list[Path]:
    """The files and folders of a study in ``out_dir`` (:data:`STUDY_FILES`), in order."""
    out_dir = Path(out_dir)
    found = [out_dir / name for name in STUDY_FILES if (out_dir / name).exists()]
    for pattern in STUDY_PATTERNS:
        found += sorted(p for p in out_dir.glob(pattern) if p not in found)
    return found


def clear_study(out_dir: Path) -> list[Path]:
    """Remove the study in ``out_dir`` (not the lock file); returns what was removed."""
    removed = study_entries(out_dir)
    for path in removed:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
    return removed


class BusyError(ConfigError):
    """Another sweep holds the output folder's lock."""


def lock_path(out_dir: Path, process: int = 0) -> Path:
    """The lock file of one process of a sweep in ``out_dir``."""
    return Path(out_dir) / (".lock" if process == 0 else f".lock-{process}")


def _holder(path: Path) -> str:
    try:
        info = json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        info = {}
    if not info:
        return "another process"
    return f"pid {info.get('pid')} on {info.get('host')} ({info.get('command', 'a sweep')})"


def _take(path: Path) -> int:
    """An open descriptor of ``path`` holding its flock, or :class:`BusyError`."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno not in (errno.EWOULDBLOCK, errno.EACCES, errno.EAGAIN):
                raise ConfigError(f"--out: cannot lock {path} ({e.strerror}); the file system"
                                  " of --out must support flock") from None
            raise BusyError(f"--out: {path.parent} is in use by {_holder(path)}; wait for it"
                            " to finish (or stop it) or choose another --out") from None
        try:  # the holder before us may have removed the file we opened: lock the new one
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)


@contextlib.contextmanager
def locked(out_dir: Path, process: int = 0, command: str = "a sweep"):
    """Hold the folder's lock for the block (:class:`BusyError`); the file is removed while held."""
    path = lock_path(out_dir, process)
    fd = _take(path)
    try:
        info = {"pid": os.getpid(), "host": socket.gethostname(), "command": command}
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps(info).encode(), 0)
        yield path
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(fd)  # releases the flock


def free_bytes(out_dir: Path) -> int | None:
    """Free bytes of the file system holding ``out_dir`` (None if unknown)."""
    try:
        return shutil.disk_usage(out_dir).free
    except OSError:
        return None


def check_disk(out_dir: Path, need: int, what: str) -> None:
    """:class:`ConfigError` when ``need`` bytes exceed the free space."""
    free = free_bytes(out_dir)
    if free is not None and need > free:
        raise ConfigError(f"--out: the sweep needs about {need / 1e9:.2f} GB of disk ({what})"
                          f" but {out_dir} has {free / 1e9:.2f} GB free; free space, choose"
                          " another --out or lower sweep.keep_checkpoints / ddpg.buffer_size")
