"""Start (and restart) a TORCS server from a user-given command, and stop only that.

TORCS leaks memory over many restarts and can hang; the reference scripts relaunched
it every few episodes with ``pkill torcs``, which kills every TORCS on the machine.
:class:`ServerLauncher` instead starts its command in a process group of its own
(``setsid``) and stops exactly that group (SIGTERM, then SIGKILL after
``stop_timeout_s``): the command and whatever it started, and nothing else. A group,
not just the child, because a wrapper script that runs TORCS without ``exec`` (Debian's
``torcs`` command is one) would otherwise die alone and leave the server holding its
UDP port, and the next launch fails with "cannot bind socket".

A server that exits within its start-up wait (a port already bound, no ``~/.torcs``, a
wrong path) is :class:`ServerStartError` at once, one line with the exit code and the
tail of the server's stderr, instead of a later "did not identify" timeout;
:meth:`ServerLauncher.status` gives the same line for a server that runs but does not
answer.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shlex
import signal
import subprocess
import tempfile
import time
from collections.abc import Sequence


def _group_alive(pgid: int) -> bool:
    """True while a process of group ``pgid`` runs (zombies, already dead, do not count)."""
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    if not os.path.isdir("/proc"):
        return True
    for pid in os.listdir("/proc"):
        if not pid.isdigit():
            continue
        try:
            with open(f"/proc/{pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":  # state, ppid, pgrp, ...
            return True
    return False


class ServerStartError(RuntimeError):
    """The server command exited during its start-up wait (the message says how)."""


def _tail(f, n_bytes: int = 400) -> str:
    """The last line(s) of the file ``f`` (at most ``n_bytes``) as one line of text."""
    if f is None:
        return ""
    try:
        f.flush()
        size = f.seek(0, os.SEEK_END)
        f.seek(max(0, size - n_bytes))
        text = f.read().decode("utf-8", "replace")
    except (OSError, ValueError):
        return ""
    return " | ".join(line.strip() for line in text.splitlines() if line.strip())


def _signal_group(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(pgid, sig)


class ServerLauncher:
    """``ServerLauncher("torcs -r ~/practice.xml")``: a restartable server process.

    Args:
      command: the command line (a string, split like a shell would, or a list).
      startup_wait_s: seconds to wait after starting before a client may identify.
      stop_timeout_s: seconds between SIGTERM and SIGKILL when stopping.
      lockstep_us: appended as TORCS' ``-t <microseconds>`` (how long the SCR server
        waits for each action; 10 ms without it) unless the command has a ``-t``
        already; the default, 1 s, is lock-step for any step a host loop takes. None:
        the command is run as given.
      cwd, env: passed to :class:`subprocess.Popen`.

    The server's stderr goes to a temporary file, whose tail :meth:`status` and
    :class:`ServerStartError` quote; its stdout is the caller's.
    """

    def __init__(self, command: str | Sequence[str], startup_wait_s: float = 3.0,
                 stop_timeout_s: float = 5.0, lockstep_us: int | None = 1_000_000,
                 cwd: str | None = None, env: dict | None = None):
        args = shlex.split(command) if isinstance(command, str) else [str(c) for c in command]
        if not args:
            raise ValueError("ServerLauncher: empty command")
        if startup_wait_s < 0 or stop_timeout_s <= 0:
            raise ValueError("ServerLauncher: startup_wait_s must be >= 0, stop_timeout_s > 0")
        if lockstep_us is not None:
            if isinstance(lockstep_us, bool) or not isinstance(lockstep_us, int) or (
                    lockstep_us <= 0):
                raise ValueError("ServerLauncher: lockstep_us must be a positive integer"
                                 f" (microseconds) or None, got {lockstep_us!r}")
            if "-t" not in args[1:]:
                args = [*args, "-t", str(lockstep_us)]
        self.args = args
        self.startup_wait_s = float(startup_wait_s)
        self.stop_timeout_s = float(stop_timeout_s)
        self.cwd, self.env = cwd, env
        self.process: subprocess.Popen | None = None
        self._stderr = None  # the running server's stderr (a temporary file)
        self._atexit = False

    @property
    def running(self) -> bool:
        """True while the command this launcher started is alive."""
        return self.process is not None and self.process.poll() is None

    def start(self) -> None:
        """Start the server unless the one we started still runs, and wait for it.

        Raises :class:`ServerStartError` when the command (and every process it started)
        has exited before ``startup_wait_s`` is over. The server is also stopped when the
        Python process exits (``atexit``; not when it is killed by a signal).
        """
        if self.running:
            return
        if self._stderr is not None:
            self._stderr.close()
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115  (lives as long as the server)
        # start_new_session: setsid() in the child, whose pid is then its group's id
        self.process = subprocess.Popen(self.args, cwd=self.cwd, env=self.env,
                                        stdin=subprocess.DEVNULL, stderr=self._stderr,
                                        start_new_session=True)
        if not self._atexit:
            # a script that dies of an exception would otherwise leave the server running
            # (in its own session, nothing else stops it), holding its UDP port
            atexit.register(self.stop)
            self._atexit = True
        deadline = time.monotonic() + self.startup_wait_s
        while True:
            if not self._alive():
                line = self.status(f" during its {self.startup_wait_s:g} s start-up wait")
                self.stop()
                raise ServerStartError(line)
            if time.monotonic() >= deadline:
                return
            time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))

    def _alive(self) -> bool:
        """Whether the command, or a process it started in its group, still runs."""
        proc = self.process
        return proc is not None and (proc.poll() is None or _group_alive(proc.pid))

    def status(self, when: str = "") -> str:
        """One line: the command, whether it runs, and the tail of its stderr."""
        proc = self.process
        cmd = shlex.join(self.args)
        if proc is None:
            return f"TORCS server {cmd!r}: not started"
        code = proc.poll()
        if code is None or self._alive():
            state = f"(pid {proc.pid}) is running"
        else:
            state = f"(pid {proc.pid}) exited with code {code}{when}"
        tail = _tail(self._stderr)
        return (f"TORCS server {cmd!r} {state}; its stderr ends: {tail!r}" if tail
                else f"TORCS server {cmd!r} {state}; its stderr is empty")

    def stop(self) -> None:
        """Stop the process group this launcher started (and nothing else).

        Also when the command itself already exited: a server it left behind in its
        group is stopped too.
        """
        proc, self.process = self.process, None
        if proc is None:
            return
        pgid = proc.pid
        _signal_group(pgid, signal.SIGTERM)
        deadline = time.monotonic() + self.stop_timeout_s
        while time.monotonic() < deadline:
            proc.poll()  # reap our child, else it counts as alive
            if not _group_alive(pgid):
                break
            time.sleep(0.02)
        else:
            _signal_group(pgid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=self.stop_timeout_s)

    def restart(self) -> None:
        """Stop our server (if it runs) and start a fresh one; also the relaunch hook."""
        self.stop()
        self.start()

    __call__ = restart  # a launcher is a relaunch hook
