"""How a sweep ends early: a stop signal, or a write error, after a chunk boundary.

A stop asked while chunk ``c`` runs, or an output that could not be written (a full
disk, a read-only file), ends the sweep at the next chunk boundary, after a checkpoint,
so that ``--resume`` loses nothing (:func:`corerl_jax.sweep.runner.run_chunks`). The
command line turns :class:`SweepInterruptedError` into exit status 128 + the signal and
:class:`corerl_jax.runtime.checkpoint.DiskError` into 4, each in one line.
"""

from __future__ import annotations

from pathlib import Path

from corerl_jax.runtime import checkpoint
from corerl_jax.sweep import saving


class SweepInterruptedError(RuntimeError):
    """The sweep stopped at a chunk boundary when asked (checkpointed if enabled).

    ``signal``: the number of the signal that asked for the stop (on this process or,
    under several processes, on the one that voted for it), None if unknown; ``saved``:
    whether the stop's checkpoint was written.
    """

    def __init__(self, message: str, *, signal: int | None = None, saved: bool = False):
        super().__init__(message)
        self.signal, self.saved = signal, saved


def as_disk_error(e: OSError, what: str = "an output", where: Path | None = None):
    """``e`` as a one-line :class:`~corerl_jax.runtime.checkpoint.DiskError` naming its path
    (``where`` when ``e`` names none)."""
    if isinstance(e, checkpoint.DiskError):
        return e
    return checkpoint.disk_error(e, Path(e.filename or where or "the output folder"), what)


def stopped(saver: saving.Saver, stop: int, failure, done: int, n_chunks: int) -> None:
    """After the chunk loop: wait for the last checkpoint, then raise why the sweep stopped
    early, if it did: a write error (of an output, then of a checkpoint; this process's
    before another's), else a stop signal. Every process takes part in the last vote
    (:meth:`.saving.Saver.settle`), so that none waits for one that failed."""
    try:
        saver.finish()
        own = None
    except checkpoint.DiskError as e:
        own = e
    all_written = saver.settle(own is None)
    if own is not None:
        saved = f"the checkpoint could not be written either ({own.strerror})"
    elif not all_written:
        saved = "another process could not write its checkpoint"
    else:
        saved = (f"the checkpoint after chunk {done} is saved (--resume continues from it)"
                 if saver.enabled else "no checkpoint (none requested)")
    if failure is not None:
        raise checkpoint.DiskError(failure.errno, f"{failure.strerror}; {saved}")
    if own is not None:
        raise own
    if stop == saving.WRITE_FAILED:
        raise checkpoint.DiskError(None, "disk: another process of the sweep could not"
                                   f" write an output (its line says which); {saved}")
    if not all_written:
        raise checkpoint.DiskError(None, f"disk: {saved} after chunk {done} (its line says"
                                   " why)")
    if stop and done < n_chunks:
        raise SweepInterruptedError(
            f"interrupted after chunk {done} of {n_chunks}"
            + ("; checkpoint saved" if saver.enabled else "; no checkpoint (none"
               " requested)"), signal=stop if 1 < stop < saving.WRITE_FAILED else None,
            saved=saver.enabled)


def close_live(live, error: BaseException) -> None:
    """After ``error`` stopped the chunk loop: results.csv with the rows so far, trackers
    closed. A write error here is raised as a DiskError unless ``error`` is one already
    (the first is the one to report; the checkpoint is written by then)."""
    interrupted = isinstance(error, SweepInterruptedError | KeyboardInterrupt)
    try:  # a tracker's run of a stopped sweep is KILLED (resumable), of a failed one FAILED
        live.close("KILLED" if interrupted else "FAILED",
                   wait=not isinstance(error, KeyboardInterrupt))
    except OSError as e:
        if not isinstance(error, checkpoint.DiskError):
            raise as_disk_error(e) from None
