"""A fake SCR server with the real server's timing, in a thread or as its own process.

``python -m tests.scr_stub --port P [--lap-ticks N]`` serves one race in lock-step until
it is stopped (what ``CORERL_TORCS_COMMAND`` names in the race tests); it takes TORCS'
``-t`` option and ignores it, as the launcher adds one.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import socket
import threading
import time

from corerl_jax.torcs import protocol


def sensor_message(speed=50.0, tp=0.1, angle=0.02, rpm=4000.0, damage=0.0, last_lap=0.0,
                   cur_lap=1.5, dist=10.0):
    track = " ".join(f"{7.5 + i:g}" for i in range(19))
    return (f"(angle {angle})(curLapTime {cur_lap:.4f})(damage {damage})(distFromStart {dist})"
            f"(distRaced {dist})(fuel 90)(gear 2)(lastLapTime {last_lap})"
            f"(opponents {' '.join(['200'] * 36)})(racePos 1)(rpm {rpm})(speedX {speed})"
            f"(speedY 0.3)(speedZ -0.1)(track {track})(trackPos {tp})"
            f"(wheelSpinVel 40 41 42 43)(z 0.34)(focus -1 -1 -1 -1 -1)")


class StubServer:
    """A fake SCR server in a thread, with the real server's timing.

    After identification it runs ticks: send the sensors, wait up to ``timeout_s`` for
    one action (None: forever, i.e. lock-step), otherwise reuse the last action and
    run the next tick anyway, so that unread sensor messages queue up on the client's
    socket as with TORCS' 10 ms default. ``distRaced`` carries the tick number.

    ``hold_ticks``: the start hold (``curLapTime`` counts up from ``-0.02 hold_ticks``,
    the car stands still and reads speedX ``rest_speed``). ``lap_ticks``: the lap clock
    restarts every that many ticks after the start (``lastLapTime`` = that lap), the
    first lap lasting ``grid_ticks`` more (it starts on the grid behind the line).
    ``console``: ``meta 1`` crashes the server (it falls silent for good, ``crashes``
    counts it) as TORCS does in console mode; :meth:`revive` is the relaunch.
    ``mode`` "silent" answers nothing; ``ignore_inits`` drops that many init strings;
    ``shutdown_after`` sends ***shutdown*** after that many actions;
    ``off_track_after`` reports trackPos 1.5 from that action on; ``port`` 0: any free one.
    """

    def __init__(self, ignore_inits=0, shutdown_after=None, off_track_after=None,
                 timeout_s=None, hold_ticks=0, rest_speed=0.0, lap_ticks=None, grid_ticks=0,
                 console=False, port=0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.port = self.sock.getsockname()[1]
        self.mode = "normal"
        self.ignore_inits = ignore_inits
        self.shutdown_after = shutdown_after
        self.off_track_after = off_track_after
        self.timeout_s, self.hold_ticks, self.rest_speed = timeout_s, hold_ticks, rest_speed
        self.lap_ticks, self.grid_ticks, self.console = lap_ticks, grid_ticks, console
        self.inits, self.actions, self.crashes, self.timeouts = [], [], 0, 0
        self.addr = None
        self.tick = 0
        self.speed = 0.0
        self.last_action = {"accel": 0.0, "brake": 0.0}
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def revive(self):
        """A relaunched server: a fresh race that waits for a client."""
        self.addr, self.mode = None, "normal"

    def _reply(self, text, addr):
        self.sock.sendto(text.encode(), addr)

    def _wait(self, timeout):
        """One datagram (text, addr) or None after ``timeout`` s (None: until stopped)."""
        end = None if timeout is None else time.monotonic() + timeout
        while not self._stop.is_set():
            left = 0.05 if end is None else end - time.monotonic()
            if left <= 0:
                return None
            self.sock.settimeout(min(left, 0.05))
            try:
                data, addr = self.sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            return data.decode(), addr
        return None

    def _sensors(self):
        t = self.tick - self.hold_ticks  # ticks since the start signal
        n = len(self.actions)
        cur, last = 0.02 * t, 0.0
        first = None if self.lap_ticks is None else self.lap_ticks + self.grid_ticks
        if first is not None and t >= first:  # the first lap also covers the grid
            k = (t - first) // self.lap_ticks
            cur = 0.02 * (t - first - k * self.lap_ticks)
            last = 0.02 * (first if k == 0 else self.lap_ticks)
        off = self.off_track_after is not None and n >= self.off_track_after
        return sensor_message(speed=self.speed, tp=1.5 if off else 0.1, cur_lap=cur,
                              last_lap=last, dist=float(self.tick))

    def _identify(self, msg, addr):
        self.inits.append(msg)
        if len(self.inits) <= self.ignore_inits:
            return
        self._reply("***identified***", addr)
        self.addr, self.tick = addr, 0
        self.speed = self.rest_speed if self.hold_ticks else 0.0
        self.last_action = {"accel": 0.0, "brake": 0.0}

    def _serve(self):
        while not self._stop.is_set():
            if self.addr is None or self.mode != "normal":  # waiting for a client
                got = self._wait(None)
                if got is None or self.mode != "normal":
                    continue
                msg, addr = got
                if msg.startswith("SCR(init"):
                    self._identify(msg, addr)
                continue
            self._reply(self._sensors(), self.addr)  # one tick
            got = self._wait(self.timeout_s)
            if self.mode != "normal":
                continue
            if got is None:
                self.timeouts += 1
            elif got[0].startswith("SCR(init"):
                self._identify(*got)
                continue
            else:
                action = protocol.parse_sensors(got[0])  # same (name value) grammar
                self.actions.append(action)
                self.last_action = action
                if action["meta"] == 1:
                    if self.console:
                        self.crashes += 1
                        self.mode = "dead"
                    else:
                        self._reply("***restart***", self.addr)
                        self.addr = None
                    continue
                if self.shutdown_after is not None and len(self.actions) > self.shutdown_after:
                    self._reply("***shutdown***", self.addr)
                    self.addr = None
                    continue
            a = self.last_action
            if self.tick >= self.hold_ticks:
                self.speed += 2.0 * a["accel"] - 3.0 * a["brake"]
            self.tick += 1

    def close(self):
        self._stop.set()
        self.thread.join(timeout=2)
        self.sock.close()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m tests.scr_stub")
    p.add_argument("--port", type=int, required=True)
    p.add_argument("--lap-ticks", type=int, default=None)
    p.add_argument("--grid-ticks", type=int, default=0)
    p.add_argument("--hold-ticks", type=int, default=0)
    p.add_argument("--off-track-after", type=int, default=None)
    p.add_argument("-t", type=int, default=None)  # TORCS' lock-step wait (the launcher's)
    a = p.parse_args(argv)
    server = StubServer(port=a.port, lap_ticks=a.lap_ticks, grid_ticks=a.grid_ticks,
                        hold_ticks=a.hold_ticks, off_track_after=a.off_track_after)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: done.set())
    with contextlib.suppress(KeyboardInterrupt):
        done.wait()
    server.close()


if __name__ == "__main__":
    main()
