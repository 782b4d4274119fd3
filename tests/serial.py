"""One test at a time across pytest-xdist workers, whatever ``--dist`` mode (tests that share
a fixed resource, such as a real TORCS server on its fixed UDP port 3001)."""

from __future__ import annotations

import contextlib
import fcntl
import os
import tempfile
import time


@contextlib.contextmanager
def serial(name: str, timeout_s: float = 3600.0):
    """Hold the lock ``name`` (a ``flock`` on a file in the temporary folder) for the block.

    Works under ``--dist worksteal`` (the repo's default), where ``xdist_group`` marks are
    ignored; the kernel releases the lock when a worker dies.
    """
    path = os.path.join(tempfile.gettempdir(), f"corerl-jax-{name}.lock")
    with open(path, "w") as f:
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"serial({name!r}): lock {path} held for"
                                       f" {timeout_s:g} s") from None
                time.sleep(0.2)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
