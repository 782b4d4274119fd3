"""UDP client of the SCR server: identification, sensors, actions, timeouts.

The server waits ~10 ms per answer, then reuses the last action and queues another
message; reading the queue in order would act on stale sensors for good, so
:meth:`ScrClient.receive` returns the NEWEST message and counts the rest in ``stale``.
"""

from __future__ import annotations

import enum
import socket
from collections.abc import Mapping, Sequence

from corerl_jax.torcs import protocol
from envs_jax import racecar

_BUFSIZE = 65536


def _text(data: bytes) -> str:
    return data.decode("ascii", errors="replace").strip().rstrip("\x00")


class ServerEvent(enum.Enum):
    """What the server said instead of sensors."""

    SHUTDOWN = "shutdown"  # the race is over
    RESTART = "restart"  # the race was restarted; identify again


class ScrClient:
    """One car's connection to an SCR server (default ``localhost:3001``, the first car).

    ``angles``: the 19 range-finder angles (degrees); ``timeout_s`` one wait's length;
    ``retries`` waits (or init sends) before :class:`TimeoutError`.
    """

    def __init__(self, host: str = "localhost", port: int = 3001, sid: str = protocol.DEFAULT_ID,
                 angles: Sequence[float] = racecar.RANGE_FINDER_DEG, timeout_s: float = 1.0,
                 retries: int = 5):
        if not (isinstance(port, int) and 0 < port < 65536):
            raise ValueError(f"ScrClient: port must be an integer in 1..65535, got {port!r}")
        if not timeout_s > 0:
            raise ValueError(f"ScrClient: timeout_s must be > 0, got {timeout_s!r}")
        if not (isinstance(retries, int) and retries >= 1):
            raise ValueError(f"ScrClient: retries must be an integer >= 1, got {retries!r}")
        self.address = (host, port)
        self.init_string = protocol.init_message(angles, sid)
        self.timeout_s = float(timeout_s)
        self.retries = retries
        self.sock: socket.socket | None = None
        self.identified = False
        self.stale = 0  # sensor messages skipped because a newer one was queued

    # --- socket --------------------------------------------------------------------
    def _socket(self) -> socket.socket:
        if self.sock is None:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.settimeout(self.timeout_s)
        return self.sock

    def close(self) -> None:
        """Close the socket (a later call reopens one and must identify again)."""
        if self.sock is not None:
            self.sock.close()
        self.sock = None
        self.identified = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def _send(self, text: str) -> None:
        self._socket().sendto(text.encode("ascii"), self.address)

    def _recv(self) -> str | None:
        """One datagram as text, or None on timeout or a refused port."""
        try:
            data, _ = self._socket().recvfrom(_BUFSIZE)
        except (TimeoutError, ConnectionRefusedError):
            return None
        return _text(data)

    def _drain(self) -> list[str]:
        sock, out = self._socket(), []
        sock.setblocking(False)
        try:
            while True:
                try:
                    data, _ = sock.recvfrom(_BUFSIZE)
                except (BlockingIOError, ConnectionRefusedError):
                    break
                out.append(_text(data))
        finally:
            sock.settimeout(self.timeout_s)
        return out

    # --- protocol ------------------------------------------------------------------
    def identify(self) -> None:
        """Send the init string until the server answers ``***identified***``."""
        for _ in range(self.retries):
            self._send(self.init_string)
            msg = self._recv()
            if msg is not None and protocol.IDENTIFIED in msg:
                self.identified = True
                return
        raise TimeoutError(
            f"SCR server at {self.address[0]}:{self.address[1]} did not identify this client"
            f" after {self.retries} tries of {self.timeout_s:g} s (is TORCS running a race"
            " with the scr_server robot on this port? see docs/torcs.md)")

    def receive(self) -> dict | ServerEvent:
        """The newest sensor message or a queued :class:`ServerEvent`; may raise TimeoutError."""
        if not self.identified:
            raise RuntimeError("ScrClient.receive: identify() first")
        for _ in range(self.retries):
            first = self._recv()
            if first is None:
                continue
            newest = None
            for msg in [first, *self._drain()]:
                event = self._server_event(msg)
                if event is not None:
                    return event
                if protocol.IDENTIFIED in msg:  # a late duplicate answer to the init string
                    continue
                if newest is not None:
                    self.stale += 1
                newest = msg
            if newest is not None:
                return protocol.parse_sensors(newest)
        raise TimeoutError(
            f"no message from the SCR server at {self.address[0]}:{self.address[1]} for"
            f" {self.retries} x {self.timeout_s:g} s (the server died or the race is paused)")

    def send_action(self, action: Mapping[str, float]) -> None:
        """Send one action (see :func:`protocol.format_action`)."""
        self._send(protocol.format_action(action))

    def request_restart(self) -> ServerEvent | None:
        """Send ``meta 1`` and wait for ``***restart***`` (None if quiet); then :meth:`identify`."""
        self.send_action({"meta": 1})
        for _ in range(self.retries):
            msg = self._recv()
            if msg is None:
                return None
            event = self._server_event(msg)
            if event is not None:
                return event
        return None

    def _server_event(self, msg: str) -> ServerEvent | None:
        """The shutdown or restart ``msg`` announces, or None."""
        for marker, event in ((protocol.SHUTDOWN, ServerEvent.SHUTDOWN),
                              (protocol.RESTART, ServerEvent.RESTART)):
            if marker in msg:
                self.identified = False
                return event
        return None
