"""The live bus: frames drained in the loop thread, sends from it, reopen with back-off.

The loop thread does all the bus I/O of a running link: `drain(now)` right before each
step takes every frame pending on the bus without blocking, then the step's frames are
sent. A link thread only opens the bus (and reopens it after a failure, with back-off);
while the bus is up it sleeps on an Event and costs nothing. (A receive thread blocked in
recv would wake once per frame and take the GIL from the loop each time, for a hand-over
the step does not need; docs/performance.md has what it cost.)

A bus error (python-can error on recv or send, interface down, bus-off, a failed open)
never ends the daemon unless `exit_on_error`: the link closes the bus, tells the
gateway (FaultBus), waits reopen_min, 2 reopen_min, ... up to reopen_max seconds between
attempts, and resumes when the bus opens and delivers again.
"""

from __future__ import annotations

import errno
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from rollcan.gateway.counts import Counts
from rollcan.gateway.schema import BusConfig

log = logging.getLogger(__name__)

SEND_ERRORS_BEFORE_REOPEN = 50
"""Consecutive failed sends (about 0.17 s at 100 Hz, three frames a step) before the bus
is reopened.

One failed send is usually a full TX queue (ENOBUFS) that clears by itself; a run of
them means the interface is gone.
"""

STABLE_AFTER = 0.5
"""s; a bus that stayed open this long (or delivered a frame) resets the back-off."""

DRAIN_MAX = 500
"""Frames taken off the bus by one `drain` at most (those the filters drop included).

So a flood cannot starve the step: decoding them takes a fraction of a 100 Hz period, and
they are several periods of a saturated 1 Mbit/s bus (8,000 frames/s), so a backlog after a
stall is caught up within a few steps (docs/performance.md, "Receive buffer"). What is
left stays queued on the bus for the next drain (nothing is lost; `drains_capped` counts
such drains).
"""

AGE_WINDOW = 0.1
"""s; a frame stamped up to this long before a step's deadline arrived at its stamp (its
samples' age then counts: rollcan.estimation.sample_age); one stamped earlier (it waited
out a stall) or on another clock arrived at the deadline of the step that drains it."""
HOLD_MAX = 1.0
"""s; a frame stamped up to this long after a step's deadline waits for a later step.

Beyond it the timestamp is taken to be on another clock than the wall clock (an
adapter's), and the frame is used by the step that drains it.
"""


class NoKernelCan(OSError):
    """The kernel has no CAN sockets: socket(AF_CAN) failed with EAFNOSUPPORT (errno 97)."""


NO_KERNEL_CAN = (
    "the kernel has no CAN support (socket(AF_CAN): address family not supported): load "
    "it with 'modprobe can-raw' (and the adapter's driver); for a bench without hardware, "
    "'modprobe vcan' and 'ip link add dev vcan0 type vcan && ip link set up vcan0'; "
    "between processes of one host without privileges, python-can's udp_multicast bus "
    "needs no kernel CAN (rollcan's bus without a config; --interface udp_multicast)"
)

NO_MULTICAST_ROUTE = (
    "udp_multicast {channel}: this host has no network interface for multicast (no "
    "default route: a container or a box with the loopback alone); as root, route it over "
    "the loopback: 'ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo', or "
    "name another bus (--interface, [bus])"
)


def bus_kwargs(bus: BusConfig) -> dict[str, Any]:
    """can.Bus keyword arguments of one [bus] table: its kwargs with the interface's
    host-only settings (BusConfig.interface_kwargs), bitrate, fd."""
    kwargs = bus.interface_kwargs()
    if bus.bitrate is not None:
        kwargs["bitrate"] = bus.bitrate
    if bus.fd:
        kwargs.setdefault("fd", True)
    return kwargs


def open_can_bus(interface: str, channel: str | int, **kwargs: Any) -> can.BusABC:
    """can.Bus(interface, channel, **kwargs), saying what to do where the host lacks what
    the interface needs: NoKernelCan for SocketCAN on a kernel without CAN, a
    CanInitializationError naming the fix for udp_multicast on a host without a
    multicast route."""
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except OSError as exc:
        if exc.errno == errno.EAFNOSUPPORT and interface == "socketcan":
            raise NoKernelCan(exc.errno, NO_KERNEL_CAN) from exc
        raise
    except can.CanInitializationError as exc:
        cause = exc.__cause__
        if interface == "udp_multicast" and getattr(cause, "errno", None) == errno.ENODEV:
            text = NO_MULTICAST_ROUTE.format(channel=channel)
            raise can.CanInitializationError(text) from exc
        raise


class BusLink:
    """Owns the python-can bus; `drain(now)` (from the loop thread) calls `on_frame(msg, t)`.

    `clock` is the loop's time, `wall` the clock the frames are stamped on (the wall clock;
    a test's fake loop clock comes with a fake wall clock, on which real stamps are on
    another clock)."""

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
        wall: Callable[[], float] = time.time,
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
        self._wall = wall  # the frames' stamps' clock
        self._lock = threading.Lock()
        self._bus: can.BusABC | None = None
        self._delivered = False  # a frame came since the bus opened (resets the back-off)
        self._held: list[can.Message] = []  # received after the deadline of the last drain
        self._stop = threading.Event()
        self._wake = threading.Event()  # stop, or the bus was closed on a failure
        self._thread = threading.Thread(target=self._run, name="rollcan-link", daemon=True)
        self._send_failures = 0
        self.drains_capped = 0
        """Drains that stopped at DRAIN_MAX, leaving frames queued for the next step."""
        self.fatal: BaseException | None = None
        """The error that ended the link when exit_on_error is set."""
        self.opened = threading.Event()
        """Set whenever the bus is open (tests and the daemon's status wait on it)."""
        self.on_first_open: Callable[[], None] | None = None
        """Called from the link thread when the bus first opens."""
        self._last_failure = ""  # the last failure logged, so a repeat is not logged again

    @property
    def bus(self) -> can.BusABC | None:
        """The open bus, or None while it is down."""
        return self._bus

    @property
    def up(self) -> bool:
        """True while a bus is open."""
        return self._bus is not None

    def start(self) -> None:
        """Start the link thread; it opens the bus."""
        self._thread.start()

    def stop(self, timeout: float = 2.0) -> None:
        """Stop the link thread and close the bus."""
        self._stop.set()
        self._wake.set()
        self._thread.join(timeout)
        self._close(self._bus)

    def drain(self, now: float) -> int:
        """Hand the frames received up to `now` to on_frame (at most DRAIN_MAX); how many.

        Called by the loop right before each step with the step's deadline as `now`: step k
        sees the frames received before deadline k, as run_frames gives a replay
        everything stamped at or before its step time. A frame's arrival time is its stamp
        on the loop's clock, as a replay's is its log time, where that is within
        AGE_WINDOW before the deadline; else the deadline. The loop wakes a little after
        the deadline, so a frame stamped after it waits for the first step whose deadline
        is at or after its stamp, and so does every frame behind it (the order is kept:
        the alive counter checks it), and an input that stops goes stale at most one step
        later than a replay of the same log shows. Stamps are on the wall clock (the
        virtual bus's send time, the kernel's receive time); a frame stamped on another
        clock (behind the wall clock, or more than HOLD_MAX ahead of it) is used by the
        step that drains it, at its deadline. Between drains the frames wait in the
        interface's receive queue (docs/performance.md, "Receive buffer": what a stall can
        fill).

        A receive error closes the bus, marks FaultBus and counts a bus error; the link
        thread reopens it after the back-off (or the link ends if exit_on_error).
        """
        on_frame = self._on_frame
        # The deadline on the frames' (wall) clock, and how far ahead a stamp may be.
        offset = self._wall() - self._clock()
        after = now + offset
        ahead = after + HOLD_MAX
        oldest = after - AGE_WINDOW

        def arrival(msg: can.Message) -> float:
            stamp = msg.timestamp
            return stamp - offset if oldest <= stamp <= after else now

        handed = 0
        held = self._held
        if held:  # stamped after an earlier deadline
            self._held = []
            for i, waiting in enumerate(held):
                if after < waiting.timestamp <= ahead:
                    self._held = held[i:]
                    break
                on_frame(waiting, arrival(waiting))
                handed += 1
        bus = self._bus
        if bus is None:
            return handed
        recv = bus.recv
        hold = self._held
        got = False
        budget = DRAIN_MAX
        while budget:
            try:
                # python-can's public recv: buses are opened without software filters
                # (daemon.open_bus_config), so recv(0) returns every queued frame.
                msg = recv(0.0)
            except Exception as exc:  # any interface error; a closed bus raises plain errors
                self._delivered = self._delivered or got
                self._fail(bus, f"receive failed: {exc}", exc)
                return handed
            if msg is None:
                break
            budget -= 1
            got = True
            # Once one frame is held, so is every later one: frames go to on_frame in the
            # order they came.
            if hold or after < msg.timestamp <= ahead:
                hold.append(msg)
            else:
                on_frame(msg, arrival(msg))
                handed += 1
        else:
            self.drains_capped += 1
        if got:
            self._delivered = True
        return handed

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
                self._fail(bus, "too many failed sends", None)
            return False
        self._send_failures = 0
        self.counts.sent += 1
        return True

    def _run(self) -> None:
        """Open the bus, sleep while it is up, reopen it with back-off after a failure."""
        backoff = self.reopen_min
        first = True
        while not self._stop.is_set():
            try:
                bus = self._open_bus()
            except Exception as exc:
                if not self._failed(f"cannot open bus: {exc}", exc):
                    return
                self._stop.wait(backoff)
                backoff = min(2 * backoff, self.reopen_max)
                continue
            self._wake.clear()
            with self._lock:
                self._delivered = False
                self._bus = bus
            opened_at = self._clock()
            self.opened.set()
            self._last_failure = ""
            if not first:
                self.counts.bus_reopens += 1
                log.warning("bus reopened")
            elif self.on_first_open is not None:
                self.on_first_open()
            first = False
            # Up: nothing to do until stop() or a failure in drain or send closes the bus.
            # The condition is checked after each clear, so no wake-up is lost.
            while not self._stop.is_set() and self._bus is bus:
                self._wake.wait()
                self._wake.clear()
            if self._stop.is_set():
                return  # stop() closes the bus
            if self._delivered or self._clock() - opened_at >= STABLE_AFTER:
                backoff = self.reopen_min  # it worked: this failure is a new one
            self._stop.wait(backoff)
            backoff = min(2 * backoff, self.reopen_max)

    def _fail(self, bus: can.BusABC, what: str, exc: BaseException | None) -> None:
        """`bus` failed (from the loop thread): close it, count, and let the link reopen it.

        Only the first failure of one open bus counts: a drain and the sends of the same
        step that fail on it are one bus error.
        """
        if not self._close(bus):
            return
        self._failed(what, exc)
        self._wake.set()

    def _failed(self, what: str, exc: BaseException | None) -> bool:
        """Count and report a bus failure; False if the link must end (exit_on_error)."""
        self.counts.bus_errors += 1
        self._on_fault()
        # The same failure again (a bus that cannot open, at every back-off) is counted
        # and logged at debug: the first said what it is, and the health line goes on.
        if what != self._last_failure:
            log.error("bus error: %s", what)
            self._last_failure = what
        else:
            log.debug("bus error again: %s", what)
        if self.exit_on_error:
            self.fatal = exc or RuntimeError(what)
            self._stop.set()
            return False
        return True

    def _close(self, bus: can.BusABC | None) -> bool:
        """Shut `bus` down if it is still the open one; False if it was not."""
        with self._lock:
            if bus is None or self._bus is not bus:
                return False
            self._bus = None
        self.opened.clear()
        try:
            bus.shutdown()
        except Exception as exc:  # closing a broken bus may fail too; it is gone either way
            log.debug("bus shutdown failed: %s", exc)
        return True

    @property
    def stopped(self) -> bool:
        """True once the link has ended (stop() or a fatal error)."""
        return self._stop.is_set()
