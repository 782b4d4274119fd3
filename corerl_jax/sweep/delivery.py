"""One tracker backend's calls, made where they cannot stall or stop the sweep.

A network tracker's calls run on a worker thread behind a bounded queue, so the chunk
loop never waits on the network; a failure costs its points, never the sweep. A local
tracker runs in the caller's thread: its ``OSError`` is the sweep's own disk error.
"""

from __future__ import annotations

import queue
import threading
import time

MAX_QUEUED_POINTS = 2_000_000  # about 16 MB of float64: beyond it new points are dropped
RETRY_SECONDS = 30.0  # after a failed call, skip the next ones for this long
STALL_SECONDS = 30.0  # closing gives up after this long without a finished call


def _first_line(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:200] if text else ''}".rstrip(": ")


class Channel:
    """Calls to one backend, in order; ``logged`` is the episodes handed over for good.

    A resume continues from ``logged``, so points queued when the process was killed are
    sent again and points counted as lost are not.
    """

    def __init__(self, name: str, *, background: bool, logged: int = 0, log=print):
        self.name, self.background, self.log = name, background, log
        self.logged, self.submitted = logged, logged  # worker side, caller side
        self.state: dict | None = None  # what the backend's open returned (None: not open)
        self.points = self.dropped = self.failed = 0
        self.error: str | None = None
        self.down_until = 0.0
        self.queued = 0  # points waiting in the queue or in the call being made
        self.lock = threading.Lock()  # for queued: both threads change it
        self.last_progress = time.monotonic()
        self.jobs: queue.Queue = queue.Queue()
        self.thread = None
        if background:
            self.thread = threading.Thread(target=self._work, name=f"corerl-{name}",
                                           daemon=True)
            self.thread.start()

    def open(self, fn, *args) -> None:
        """Start the backend's runs (``fn`` returns its resume state)."""
        self._put(("open", fn, args, 0))

    def call(self, fn, *args, points: int = 0, always: bool = False) -> None:
        """Queue ``fn(*args)``; dropped if full, skipped while down unless ``always``."""
        self.points += points
        if self.background and points and self.queued + points > MAX_QUEUED_POINTS:
            self._lost(points, "the queue was full", worker=False)
            return
        self._put(("always" if always else "call", fn, args, points))

    def mark(self, episodes: int) -> None:
        """Episodes ``..episodes`` are handed over once the calls before this are made."""
        self.submitted = episodes
        self._put(("mark", None, (episodes,), 0))

    def _put(self, job) -> None:
        if not self.background:
            self._run(job)  # local: its OSError is the caller's
            return
        with self.lock:
            self.queued += job[3]
        self.jobs.put(job)

    def _work(self) -> None:
        while (job := self.jobs.get()) is not None:
            try:
                self._run(job)
            except Exception as e:  # a tracker's failure never stops a sweep
                self._failed(job, e)
            finally:
                with self.lock:
                    self.queued -= job[3]
                self.last_progress = time.monotonic()

    def _run(self, job) -> None:
        kind, fn, args, n = job
        if kind == "mark":
            self.logged = args[0]
        elif kind == "open":
            self.state = fn(*args)
        elif self.state is None or (kind == "call" and time.monotonic() < self.down_until):
            self._lost(n, None)  # its runs never opened, or the backend is down
        else:
            fn(*args)

    def _failed(self, job, e: Exception) -> None:
        self.down_until = time.monotonic() + RETRY_SECONDS
        self._lost(job[3], _first_line(e))

    def _lost(self, n: int, why: str | None, worker: bool = True) -> None:
        if worker:
            self.failed += n
        else:
            self.dropped += n
        if why is not None and self.error is None:
            self.error = why
            self.log(f"warning: {self.name}: {why}; the sweep goes on (results.csv has every"
                     " point) and says at the end how many points this tracker missed")

    def close(self, wait: bool = True) -> int:
        """Wait for the queued calls while they progress; returns the points not delivered."""
        if self.thread is not None:
            self.jobs.put(None)
            self.last_progress = time.monotonic()
            while wait and self.thread.is_alive():
                self.thread.join(timeout=0.2)
                if time.monotonic() - self.last_progress > STALL_SECONDS:
                    break
            self.thread = None
        return self.failed + self.dropped + max(self.queued, 0)

    def report(self, lost: int) -> str | None:
        """The end-of-sweep line on points not delivered (None when all were)."""
        if lost <= 0:
            return None
        why = f" (first error: {self.error})" if self.error else " (no answer in time)"
        return (f"warning: {self.name}: {lost:,} of {self.points:,} points were not delivered"
                f"{why}; results.csv has them all")
