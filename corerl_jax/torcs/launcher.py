"""Start (and restart) a TORCS server from a user-given command, and stop only that.

TORCS leaks memory over many restarts and can hang; the reference scripts relaunched
it every few episodes with ``pkill torcs``, which kills every TORCS on the machine.
:class:`ServerLauncher` instead starts its command in a process group of its own
(``setsid``) and stops exactly that group (SIGTERM, then SIGKILL after
``stop_timeout_s``): the command and whatever it started, and nothing else. A group,
not just the child, because a wrapper script that runs TORCS without ``exec`` (Debian's
``torcs`` command is one) would otherwise die alone and leave the server holding its
UDP port, and the next launch fails with "cannot bind socket".
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shlex
import signal
import subprocess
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
        self._atexit = False

    @property
    def running(self) -> bool:
        """True while the command this launcher started is alive."""
        return self.process is not None and self.process.poll() is None

    def start(self) -> None:
        """Start the server unless the one we started still runs.

        The server is also stopped when the Python process exits (``atexit``; not when
        it is killed by a signal).
        """
        if self.running:
            return
        # start_new_session: setsid() in the child, whose pid is then its group's id
        self.process = subprocess.Popen(self.args, cwd=self.cwd, env=self.env,
                                        stdin=subprocess.DEVNULL, start_new_session=True)
        if not self._atexit:
            # a script that dies of an exception would otherwise leave the server running
            # (in its own session, nothing else stops it), holding its UDP port
            atexit.register(self.stop)
            self._atexit = True
        time.sleep(self.startup_wait_s)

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
