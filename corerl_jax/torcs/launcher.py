"""Start (and restart) a TORCS server from a user-given command, and stop only that.

TORCS leaks memory over many restarts and can hang; the reference scripts relaunched
it every few episodes with ``pkill torcs``, which kills every TORCS on the machine.
:class:`ServerLauncher` instead keeps the one process it started and terminates only
that child (``terminate``, then ``kill`` after ``stop_timeout_s``). If the command is a
wrapper script, make it ``exec`` TORCS so that the child IS the server.
"""

from __future__ import annotations

import shlex
import subprocess
import time
from collections.abc import Sequence


class ServerLauncher:
    """``ServerLauncher("torcs -r ~/practice.xml")``: a restartable server process.

    Args:
      command: the command line (a string, split like a shell would, or a list).
      startup_wait_s: seconds to wait after starting before a client may identify.
      stop_timeout_s: seconds between ``terminate`` and ``kill`` when stopping.
      cwd, env: passed to :class:`subprocess.Popen`.
    """

    def __init__(self, command: str | Sequence[str], startup_wait_s: float = 3.0,
                 stop_timeout_s: float = 5.0, cwd: str | None = None,
                 env: dict | None = None):
        args = shlex.split(command) if isinstance(command, str) else [str(c) for c in command]
        if not args:
            raise ValueError("ServerLauncher: empty command")
        if startup_wait_s < 0 or stop_timeout_s <= 0:
            raise ValueError("ServerLauncher: startup_wait_s must be >= 0, stop_timeout_s > 0")
        self.args = args
        self.startup_wait_s = float(startup_wait_s)
        self.stop_timeout_s = float(stop_timeout_s)
        self.cwd, self.env = cwd, env
        self.process: subprocess.Popen | None = None

    @property
    def running(self) -> bool:
        """True while the process this launcher started is alive."""
        return self.process is not None and self.process.poll() is None

    def start(self) -> None:
        """Start the server unless the one we started still runs."""
        if self.running:
            return
        self.process = subprocess.Popen(self.args, cwd=self.cwd, env=self.env,
                                        stdin=subprocess.DEVNULL)
        time.sleep(self.startup_wait_s)

    def stop(self) -> None:
        """Stop the process this launcher started (and nothing else)."""
        proc, self.process = self.process, None
        if proc is None or proc.poll() is not None:
            return
        proc.terminate()
        try:
            proc.wait(timeout=self.stop_timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=self.stop_timeout_s)

    def restart(self) -> None:
        """Stop our server (if it runs) and start a fresh one; also the relaunch hook."""
        self.stop()
        self.start()

    __call__ = restart  # a launcher is a relaunch hook
