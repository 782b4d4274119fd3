"""How a sweep ends early: a stop signal, or a write error, after a chunk boundary.

Either ends the sweep at the next chunk boundary after a checkpoint, so ``--resume``
loses nothing. The CLI maps :class:`SweepInterruptedError` to exit 128 + the signal and
``DiskError`` to 4.
"""

from __future__ import annotations

from pathlib import Path

from corerl_jax.runtime import checkpoint
from corerl_jax.sweep import saving


class SweepInterruptedError(RuntimeError):
    """The sweep stopped at a chunk boundary when asked; ``signal`` (or None) and ``saved``."""

    def __init__(self, message: str, *, signal: int | None = None, saved: bool = False):
        super().__init__(message)
        self.signal, self.saved = signal, saved


def as_disk_error(e: OSError, what: str = "an output", where: Path | None = None):
    """``e`` as a one-line ``DiskError`` naming its path (``where`` when ``e`` names none)."""
    if isinstance(e, checkpoint.DiskError):
        return e
    return checkpoint.disk_error(e, Path(e.filename or where or "the output folder"), what)


def stopped(saver: saving.Saver, stop: int, failure, done: int, n_chunks: int) -> None:
    """After the chunk loop: wait for the last checkpoint, then raise why the sweep stopped.

    A write error (output before checkpoint, this process before another) wins over a signal.
    Every process joins the last vote, so none waits for one that failed.
    """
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
    """After ``error``: results.csv so far, trackers closed; a write error here is a DiskError."""
    interrupted = isinstance(error, SweepInterruptedError | KeyboardInterrupt)
    try:  # a tracker's run of a stopped sweep is KILLED (resumable), of a failed one FAILED
        live.close("KILLED" if interrupted else "FAILED",
                   wait=not isinstance(error, KeyboardInterrupt))
    except OSError as e:
        if not isinstance(error, checkpoint.DiskError):
            raise as_disk_error(e) from None
