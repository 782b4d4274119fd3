"""Atomic file writes: a reader never sees a partial file, and a crash keeps the old one.

Every file a sweep writes into its folder goes through :func:`atomic_write`; a checkpoint
folder is renamed into place and made durable with :func:`fsync_dir`. It knows nothing of
what is written: ``write(f)`` fills the file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write", "fsync_dir"]


def atomic_write(path: str | os.PathLike, write, *, binary: bool = False) -> Path:
    """Call ``write(f)`` on a temporary file beside ``path``, fsync it, rename it over (a
    failed ``write`` leaves ``path`` untouched); ``binary``: a bytes file. Returns ``path``."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        mode_flags = {"mode": "wb"} if binary else {"mode": "w", "newline": "",
                                                    "encoding": "utf-8"}
        with os.fdopen(fd, **mode_flags) as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        # mkstemp creates the file 0600; give it the mode an ordinary open() would.
        try:
            mode = path.stat().st_mode & 0o777
        except FileNotFoundError:
            mode = 0o644
        os.chmod(tmp_name, mode)
        os.replace(tmp_name, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise
    fsync_dir(directory)  # make the rename itself durable
    return path


def fsync_dir(path: str | os.PathLike) -> None:
    """fsync a directory, so that a rename into it survives a crash (best effort: not
    every platform can open a directory)."""
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
