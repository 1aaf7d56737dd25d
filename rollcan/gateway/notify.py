"""The systemd notify protocol, implemented directly: one datagram to $NOTIFY_SOCKET.

sd_notify(3): the variable names an AF_UNIX socket path, or an abstract socket when it
starts with '@'. Each message is "KEY=value" lines in one SOCK_DGRAM datagram.
WATCHDOG_USEC (and WATCHDOG_PID, if set, must be our pid) gives the watchdog interval.
Without NOTIFY_SOCKET every call is a no-op, so the daemon runs the same outside systemd.
"""

from __future__ import annotations

import logging
import os
import socket
from collections.abc import Mapping

log = logging.getLogger(__name__)


class SystemdNotifier:
    """Sends sd_notify messages; silent when not started by systemd."""

    def __init__(self, env: Mapping[str, str] | None = None) -> None:
        env = os.environ if env is None else env
        address = env.get("NOTIFY_SOCKET", "")
        self._address: str | bytes | None = None
        if address.startswith("@"):
            self._address = b"\0" + address[1:].encode()
        elif address.startswith("/"):
            self._address = address
        self._sock: socket.socket | None = None
        self.watchdog_interval: float | None = None
        """Seconds between WATCHDOG=1 pings (half of WatchdogSec), or None if not asked."""
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        if usec and (not pid or pid == str(os.getpid())):
            try:
                self.watchdog_interval = int(usec) / 2e6
            except ValueError:
                log.warning("ignoring WATCHDOG_USEC=%r: not an integer", usec)

    @property
    def enabled(self) -> bool:
        """True if NOTIFY_SOCKET names a socket."""
        return self._address is not None

    def notify(self, message: str) -> bool:
        """Send `message` (e.g. "READY=1"); False if disabled or the send failed."""
        if self._address is None:
            return False
        try:
            if self._sock is None:
                self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                # Never block the loop on a full queue (Linux queues only 10 datagrams
                # per unix socket by default): a dropped ping is better than a stalled loop.
                self._sock.setblocking(False)
            self._sock.sendto(message.encode(), self._address)
        except OSError as exc:
            # systemd gone or socket full: the watchdog will say so; do not die for it.
            log.warning("sd_notify %r failed: %s", message.split("=", 1)[0], exc)
            return False
        return True

    def ready(self, status: str = "") -> bool:
        """READY=1, with an optional STATUS line."""
        return self.notify("READY=1" + (f"\nSTATUS={status}" if status else ""))

    def watchdog(self) -> bool:
        """WATCHDOG=1: the main loop is alive."""
        return self.notify("WATCHDOG=1")

    def status(self, status: str) -> bool:
        """STATUS=..., shown by systemctl status."""
        return self.notify(f"STATUS={status}")

    def stopping(self) -> bool:
        """STOPPING=1."""
        return self.notify("STOPPING=1")

    def close(self) -> None:
        """Close the socket."""
        if self._sock is not None:
            self._sock.close()
            self._sock = None
