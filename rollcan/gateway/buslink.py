"""The live bus: a receive thread, sends from the loop, and reopen with back-off on failure.

A bus error (python-can error on recv or send, interface down, bus-off, a failed open)
never ends the daemon unless `exit_on_error`: the link closes the bus, tells the
gateway (FaultBus), waits reopen_min, 2 reopen_min, ... up to reopen_max seconds between
attempts, and resumes when the bus opens and delivers again.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable

import can

from rollcan.gateway.counts import Counts

log = logging.getLogger(__name__)

SEND_ERRORS_BEFORE_REOPEN = 50
"""Consecutive failed sends (0.5 s at 100 Hz, two frames a step) before the bus is reopened.

One failed send is usually a full TX queue (ENOBUFS) that clears by itself; a run of
them means the interface is gone.
"""

STABLE_AFTER = 0.5
"""s; a bus that stayed open this long (or delivered a frame) resets the back-off."""

RECV_TIMEOUT = 0.05
"""s; how long one recv blocks, which bounds how fast the thread sees a stop request."""


class BusLink:
    """Owns the python-can bus; `on_frame(msg, now)` is called from the receive thread."""

    def __init__(
        self,
        open_bus: Callable[[], can.BusABC],
        on_frame: Callable[[can.Message, float], None],
        on_fault: Callable[[], None],
        counts: Counts,
        reopen_min: float = 0.1,
        reopen_max: float = 10.0,
        exit_on_error: bool = False,
        send_timeout: float = 0.005,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._open_bus = open_bus
        self._on_frame = on_frame
        self._on_fault = on_fault
        self.counts = counts
        self.reopen_min = reopen_min
        self.reopen_max = reopen_max
        self.exit_on_error = exit_on_error
        self.send_timeout = send_timeout
        self._clock = clock
        self._lock = threading.Lock()
        self._bus: can.BusABC | None = None
        self._stop = threading.Event()
        self._reopen = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rollcan-rx", daemon=True)
        self._send_failures = 0
        self.fatal: BaseException | None = None
        """The error that ended the link when exit_on_error is set."""
        self.opened = threading.Event()
        """Set whenever the bus is open (tests and the daemon's status wait on it)."""

    @property
    def bus(self) -> can.BusABC | None:
        """The open bus, or None while it is down."""
        return self._bus

    @property
    def up(self) -> bool:
        """True while a bus is open."""
        return self._bus is not None

    def start(self) -> None:
        """Start the receive thread; it opens the bus."""
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the receive thread and close the bus."""
        self._stop.set()
        self._thread.join(timeout)
        self._close()

    def send(self, msg: can.Message) -> bool:
        """Send one frame; False (counted) if the bus is down or the send failed."""
        bus = self._bus
        if bus is None:
            self.counts.send_skipped += 1
            return False
        try:
            bus.send(msg, timeout=self.send_timeout)
        except Exception as exc:  # any interface error; a closed bus raises plain errors too
            self.counts.send_errors += 1
            self._send_failures += 1
            self._on_fault()
            if self._send_failures == 1:
                log.warning("send failed: %s", exc)
            if self._send_failures >= SEND_ERRORS_BEFORE_REOPEN or self.exit_on_error:
                log.error("%d sends failed in a row: reopening the bus", self._send_failures)
                self._send_failures = 0
                self._reopen.set()
            return False
        self._send_failures = 0
        self.counts.sent += 1
        return True

    def _run(self) -> None:
        backoff = self.reopen_min
        opened_at = -float("inf")
        first = True
        while not self._stop.is_set():
            bus = self._bus
            if bus is None:
                try:
                    bus = self._open_bus()
                except Exception as exc:
                    if not self._failed(f"cannot open bus: {exc}", exc):
                        return
                    self._stop.wait(backoff)
                    backoff = min(2 * backoff, self.reopen_max)
                    continue
                with self._lock:
                    self._bus = bus
                opened_at = self._clock()
                self.opened.set()
                if not first:
                    self.counts.bus_reopens += 1
                    log.warning("bus reopened")
                first = False
            if self._clock() - opened_at >= STABLE_AFTER:
                backoff = self.reopen_min  # it stayed up: the next failure is a new one
            try:
                msg = bus.recv(timeout=RECV_TIMEOUT)
            except Exception as exc:
                self._close()
                if not self._failed(f"receive failed: {exc}", exc):
                    return
                self._stop.wait(backoff)
                backoff = min(2 * backoff, self.reopen_max)
                continue
            if self._reopen.is_set():
                self._reopen.clear()
                self._close()
                if not self._failed("too many failed sends", None):
                    return
                self._stop.wait(backoff)
                backoff = min(2 * backoff, self.reopen_max)
                continue
            if msg is not None:
                # A frame arrived: the bus works, so the next failure starts the back-off anew.
                backoff = self.reopen_min
                self._on_frame(msg, self._clock())

    def _failed(self, what: str, exc: BaseException | None) -> bool:
        """Count and report a bus failure; False if the link must end (exit_on_error)."""
        self.counts.bus_errors += 1
        self._on_fault()
        log.error("bus error: %s", what)
        if self.exit_on_error:
            self.fatal = exc or RuntimeError(what)
            self._stop.set()
            return False
        return True

    def _close(self) -> None:
        with self._lock:
            bus, self._bus = self._bus, None
        self.opened.clear()
        if bus is not None:
            try:
                bus.shutdown()
            except Exception as exc:  # closing a broken bus may fail too; it is gone either way
                log.debug("bus shutdown failed: %s", exc)

    @property
    def stopped(self) -> bool:
        """True once the link has ended (stop() or a fatal error)."""
        return self._stop.is_set()
