"""The run loop's checkpoints: when to save, saving in the background, resuming.

Every process saves its own rows. Save and stop are votes of every process (any wins, a
stop carrying its signal); each prunes only steps older than every process's newest, so
all hold a common step to resume from.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import time
from pathlib import Path

import jax
import numpy as np

from corerl_jax.runtime import checkpoint
from corerl_jax.sweep.plan import checkpoints_enabled

MAX_STEPS = 8  # newest steps compared across processes when resuming
WRITE_FAILED = 1 << 16  # a stop vote: an output could not be written (beyond any signal)


def agree(values) -> np.ndarray:
    """Every process's ``values`` (int32), stacked ``[processes, n]``."""
    x = np.asarray(values, np.int32).reshape(-1)
    if jax.process_count() == 1:
        return x[None]
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x)).reshape(jax.process_count(), -1)


def check_same_config(record: dict) -> None:
    """:class:`~corerl_jax.runtime.checkpoint.ResumeError` unless every process has ``record``."""
    if jax.process_count() == 1:
        return
    h = hashlib.sha256(json.dumps(record, sort_keys=True).encode()).digest()
    votes = agree(np.frombuffer(h[:8], np.int32))
    if not (votes == votes[0]).all():
        raise checkpoint.ResumeError("--distributed: the processes were given different"
                                     " configs or flags; give every process the same ones")


class Saver:
    """When to checkpoint, and the background writer of this process's rows."""

    def __init__(self, sw, out_dir: Path | None, start: int, rows: np.ndarray,
                 clock=time.monotonic):
        s = sw.cfg.sweep
        self.enabled = out_dir is not None and checkpoints_enabled(sw.cfg)
        self.every, self.seconds = s.checkpoint_every, s.checkpoint_minutes * 60.0
        self.record, self.rows, self.clock = sw.record, rows, clock
        self.last_chunk, self.last_time = start, clock()
        self.writer = (checkpoint.Checkpointer(out_dir, s.keep_checkpoints,
                                               jax.process_index(), jax.process_count(),
                                               start=start)
                       if self.enabled else None)

    def decide(self, done: int, n_chunks: int, stop: int) -> tuple[bool, int]:
        """``(save, stop)`` after ``done`` chunks, the same on every process (largest stop vote)."""
        stop = int(stop)
        due = self.enabled and (
            bool(stop) or done == n_chunks
            or bool(self.every and done - self.last_chunk >= self.every)
            or bool(self.seconds and self.clock() - self.last_time >= self.seconds))
        if jax.process_count() > 1:
            votes = agree([stop, due, self.written()])
            stop, due = int(votes[:, 0].max()), bool(votes[:, 1].any()) and self.enabled
            if self.enabled:
                self.writer.prune(int(votes[:, 2].min()))
        return due, stop

    def written(self) -> int:
        """The newest step this process's writer has finished (its start before any)."""
        return self.writer.written if self.writer is not None else -1

    def settle(self, written: bool = True) -> bool:
        """After the last write: whether every process's write went well; then prune to ``keep``."""
        if jax.process_count() == 1:
            return written
        votes = agree([self.written(), written])
        if self.enabled:
            self.writer.prune(int(votes[:, 0].min()))
        return bool(votes[:, 1].all())

    def snapshot(self, state):
        """This process's rows of ``state`` on the host (waits for the chunk)."""
        self.writer.check()  # a failed write stops the sweep at the next chunk
        return checkpoint.Checkpointer.host_copy(state)

    def submit(self, done: int, host_state, gathered: dict) -> None:
        """Write the checkpoint after ``done`` chunks in the background."""
        metrics = {k: v[self.rows] for k, v in gathered.items()}
        self.writer.submit(done, host_state, metrics, self.record)
        self.last_chunk, self.last_time = done, self.clock()

    def finish(self) -> None:
        """Wait for the write in progress (raises its :class:`DiskError`)."""
        if self.writer is not None:
            self.writer.wait()

    def close(self) -> None:
        """Wait for the write in progress, ignoring its error (another one is raised)."""
        with contextlib.suppress(Exception):  # the error in flight is the one to report
            self.finish()


def _global(local: np.ndarray, like, rows: np.ndarray):
    """A global array shaped and sharded like ``like`` from this process's ``rows``."""
    def block(index):
        wanted = np.arange(like.shape[0])[index[0]]
        return np.asarray(local[np.searchsorted(rows, wanted)][(slice(None), *index[1:])],
                          like.dtype)

    return jax.make_array_from_callback(like.shape, like.sharding, block)


def restore(out_dir: Path, candidates: list[int], state, gathered: dict, rows: np.ndarray,
            log=print) -> tuple[int, object]:
    """Restore the newest intact checkpoint (an older one if corrupt): ``(step, state)``."""
    folder = checkpoint.root(out_dir, jax.process_index(), jax.process_count())
    mine = np.full(MAX_STEPS, -1, np.int32)
    mine[: min(MAX_STEPS, len(candidates))] = candidates[:MAX_STEPS]
    common = set.intersection(*(set(r.tolist()) for r in agree(mine))) - {-1}
    for step in sorted(common, reverse=True):  # the same order on every process
        try:
            arrays, _ = checkpoint.load_step(folder, step)
            host = checkpoint.fill_tree(state, arrays)
            metrics = {k: arrays[f"metrics/{k}"] for k in gathered}
            ok = all(m.shape == gathered[k][rows].shape for k, m in metrics.items())
            reason = "its metrics do not fit this sweep"
        except (checkpoint.ResumeError, KeyError) as e:
            ok, reason = False, str(e)
        if not ok:
            log(checkpoint.damaged_warning(step, reason))
        if agree([ok]).all():
            for k, m in metrics.items():
                gathered[k][rows] = m
            return step, jax.tree.map(lambda x, like: _global(x, like, rows), host, state)
    raise checkpoint.ResumeError(f"--resume: no intact checkpoint in {folder} (each one is"
                                 " corrupt, incomplete or missing on some process); start"
                                 " afresh with --overwrite")
