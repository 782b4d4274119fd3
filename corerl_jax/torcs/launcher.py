"""Start (and restart) a TORCS server from a user-given command, and stop only that.

The command runs in a process group of its own, and only that group is stopped: a
wrapper that runs TORCS without ``exec`` would otherwise leave the UDP port bound, and
``pkill torcs`` would kill every TORCS. A start-up exit is :class:`ServerStartError`.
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
    """True while a non-zombie process of group ``pgid`` runs."""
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
    """The last line(s) of ``f`` (at most ``n_bytes``) as one line."""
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

    ``command``: a shell-split string or a list. ``lockstep_us`` is appended as ``-t``
    unless the command has one (default 1 s: lock-step for any host step; None: as given).
    The server's stderr goes to a temporary file that :meth:`status` quotes.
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
        """Start the server unless ours runs, wait ``startup_wait_s``; :class:`ServerStartError`."""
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
        """Stop the process group this launcher started, even after the command itself exited."""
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
        """Stop our server (if it runs) and start a fresh one; the relaunch hook."""
        self.stop()
        self.start()

    __call__ = restart  # a launcher is a relaunch hook
