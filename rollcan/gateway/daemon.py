"""`rollcan run`: the live loop around `Gateway.step`, with systemd notify and signals.

The loop runs on absolute deadlines t_start + k * period of time.monotonic(): it does not
drift, and a late wake-up skips the missed deadlines (each counted as an overrun) instead
of running them back to back. Each step: drain the bus (every frame received since the
previous step, decoded with the deadline as arrival time) -> snapshot ->
EstimatorBank.step -> encode -> send. All bus I/O is in the loop thread; the link's own
thread only (re)opens the bus.

SIGTERM / SIGINT end the loop within one period (status 0). SIGHUP reloads the config file
in the loop thread, between two steps: a valid new config replaces the running one (the
estimators restart from zero and the bus is reopened); a refused one (any error, named
with the file and the key) is logged and changes nothing: the same gateway, counts,
estimators and bus go on (the deadlines spent loading it count as overruns).

Any exception inside a loop iteration is logged with its traceback (the first, then at
most one a health interval), counted (`loop_errors`), and the loop goes on with the next
deadline. The systemd watchdog is fed only after an iteration that completed, so a loop
that fails at every step is restarted by systemd (WatchdogSec), and nothing else is.
"""

from __future__ import annotations

import logging
import math
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can

from rollcan.gateway.adapted_state import SAVE_INTERVAL, StateFile
from rollcan.gateway.buslink import DRAIN_MAX, BusLink, bus_kwargs, open_can_bus
from rollcan.gateway.config import BusConfig, GatewayConfig, load_config, with_bus
from rollcan.gateway.counts import Counts, summary
from rollcan.gateway.notify import SystemdNotifier
from rollcan.gateway.stats import DaemonStats, states_dict, stop_summary
from rollcan.gateway.step import Bank, Gateway, StepResult, adaptive
from rollcan.vehicle import ConfigError

log = logging.getLogger(__name__)

BusFactory = Callable[[GatewayConfig, list[dict[str, Any]]], can.BusABC]

_RESTART = -1
"""`_loop`'s status when a reloaded config replaces the running one."""


def open_python_can_bus(config: GatewayConfig, filters: list[dict[str, Any]]) -> can.BusABC:
    """can.Bus from the [bus] config, receiving only `filters` (kernel-side on SocketCAN)."""
    return open_bus_config(config.bus, filters)


KERNEL_FILTERED = frozenset({"socketcan"})
"""Interfaces whose receive filters run in the kernel or the adapter: only they are given
can_filters. python-can filters the others in software inside recv, and recv(0) returns
None at the first frame it filters out, which would end a drain early; unfiltered, every
frame reaches the decoder, which counts the unmapped ones as ignored."""


def open_bus_config(bus: BusConfig, filters: list[dict[str, Any]] | None) -> can.BusABC:
    """can.Bus of one [bus] table (kernel filters where the interface has them).

    buslink.NoKernelCan, with what to do, when the interface is SocketCAN and the kernel
    has no CAN.
    """
    kwargs = bus_kwargs(bus)
    if bus.interface in KERNEL_FILTERED and filters is not None:
        kwargs["can_filters"] = filters
    return open_can_bus(bus.interface, bus.channel, **kwargs)


def _open_output_bus(config: GatewayConfig) -> can.BusABC:
    """can.Bus of the [output_bus] table (no receive filters: its frames are only counted)."""
    if config.output_bus is None:
        raise ValueError("no [output_bus] in the config")
    return open_bus_config(config.output_bus, None)


class Daemon:
    """The running gateway. `run()` blocks until `stop()` (or a signal); returns the status.

    `clock` (s, monotonic) and `sleep` (s) are the loop's time: a test gives a fake pair
    that advances only when the loop sleeps, and the loop runs deterministically on it;
    `wall` is the clock the frames are stamped on (BusLink), which such a test fakes too.
    """

    def __init__(
        self,
        config: GatewayConfig,
        *,
        config_path: str | Path | None = None,
        bus_overrides: dict[str, Any] | None = None,
        open_bus: BusFactory = open_python_can_bus,
        open_output_bus: Callable[[GatewayConfig], can.BusABC] | None = None,
        notifier: SystemdNotifier | None = None,
        bank_factory: Callable[[GatewayConfig], Bank] | None = None,
        gateway_factory: Callable[[GatewayConfig, Bank | None], Gateway] = Gateway,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
        wall: Callable[[], float] = time.time,
        on_step: Callable[[StepResult], None] | None = None,
    ) -> None:
        self.config = config
        self.on_step = on_step
        """Called with each step's result after its frames are sent (a live view); one
        that raises is dropped and logged, and the gateway runs on."""
        self.config_path = config_path
        self.bus_overrides = bus_overrides or {}
        self._open_bus = open_bus
        self._open_output_bus = open_output_bus or _open_output_bus
        self.notifier = notifier if notifier is not None else SystemdNotifier()
        self._bank_factory = bank_factory
        self._gateway_factory = gateway_factory
        self._clock = clock
        self._wall = wall
        self._sleep = sleep
        self._stop = threading.Event()
        self._reload = threading.Event()
        self.gateway: Gateway | None = None
        self.link: BusLink | None = None
        self.out_link: BusLink | None = None
        """The [output_bus] link, or None: outputs go to `link`."""
        self.stats: DaemonStats | None = None
        self._state_file: StateFile | None = None  # of the running config, set by _start
        self._next: tuple[GatewayConfig, Gateway] | None = None  # accepted by a reload
        self._started: float | None = None  # clock() at the first step: uptime counts from it
        self.running = threading.Event()
        """Set once the loop is stepping (after READY=1)."""

    def stop(self) -> None:
        """End the loop at the next step (safe from a signal handler or another thread)."""
        self._stop.set()

    def request_reload(self) -> None:
        """Reload the config file before the next step (SIGHUP)."""
        self._reload.set()

    def install_signal_handlers(self) -> None:
        """SIGTERM/SIGINT stop, SIGHUP reloads. Only from the main thread."""
        signal.signal(signal.SIGTERM, lambda *_: self.stop())
        signal.signal(signal.SIGINT, lambda *_: self.stop())
        signal.signal(signal.SIGHUP, lambda *_: self.request_reload())

    def run(self) -> int:
        """Run until stopped; 0 on a clean stop, 1 on a fatal bus error (exit_on_error)."""
        first = True
        gateway = self._make_gateway(self.config)
        while True:
            self._start(self.config, gateway)
            if first:
                self.notifier.ready(f"running at {self.config.rate_hz:g} Hz")
                first = False
            status = self._loop()
            self._shutdown()
            if status != _RESTART:
                break
            assert self._next is not None and self.gateway is not None
            self.config, gateway = self._next
            gateway.counts.add(self.gateway.counts_snapshot())  # totals since the start
        self.notifier.stopping()
        self.notifier.close()
        return status

    def _make_gateway(self, config: GatewayConfig) -> Gateway:
        bank = self._bank_factory(config) if self._bank_factory else None
        return self._gateway_factory(config, bank)

    def _start(self, config: GatewayConfig, gateway: Gateway) -> None:
        filters = gateway.can_filters()
        self.link = BusLink(
            open_bus=lambda: self._open_bus(config, filters),
            on_frame=gateway.on_frame,
            on_fault=gateway.mark_bus_fault,
            counts=gateway.counts,
            reopen_min=config.bus.reopen_min,
            reopen_max=config.bus.reopen_max,
            exit_on_error=config.bus.exit_on_error,
            send_timeout=config.period / 2,
            clock=self._clock,
            wall=self._wall,
        )
        self.gateway = gateway
        before = self.stats
        self.stats = DaemonStats(
            config.stats_file,
            config.prometheus_file,
            source=config.source,
            interface=config.bus.interface,
            channel=config.bus.channel,
            rate_hz=config.rate_hz,
            health_interval=config.health_interval,
            inputs=[m.name for m in config.inputs],
        )
        if before is not None:  # a reload: the daemon's start, not the reload's
            self.stats.started, self.stats.writes = before.started, before.writes
        self._load_adapted(config, gateway)

        def running() -> None:  # once the bus is open, not before: it may never open
            log.info(
                "rollcan running: %s %s, %d inputs mapped from %s, %g Hz",
                config.bus.interface,
                config.bus.channel,
                len(config.inputs),
                config.dbc,
                config.rate_hz,
            )

        self.link.on_first_open = running
        self.link.start()
        self.out_link = None
        if config.output_bus is not None:
            out = config.output_bus

            def on_output_bus_frame(msg: can.Message, now: float) -> None:
                gateway.counts.output_bus_received += 1  # drained so no queue grows

            self.out_link = BusLink(
                open_bus=lambda: self._open_output_bus(config),
                on_frame=on_output_bus_frame,
                on_fault=gateway.mark_bus_fault,
                counts=gateway.counts,
                reopen_min=out.reopen_min,
                reopen_max=out.reopen_max,
                exit_on_error=out.exit_on_error,
                send_timeout=config.period / 2,
                clock=self._clock,
                wall=self._wall,
            )
            self.out_link.start()

    def _load_adapted(self, config: GatewayConfig, gateway: Gateway) -> None:
        """Start the estimators from what an earlier run learnt (the state file)."""
        self._state_file = None
        if not config.estimator.adapt:
            log.info("adaptation off ([estimator] adapt = false): the vehicle file's roll model")
            return
        if not any(m.name == "roll_rate" for m in config.inputs):
            log.warning(
                "no roll-rate sensor mapped: the roll model cannot be learnt while driving "
                "(the vehicle file's is used); the accelerometer's bias still is"
            )
        bank = adaptive(gateway.bank)
        if config.state_file is None or bank is None:
            return
        self._state_file = StateFile(config.state_file, config.vehicle)
        if self._state_file.load_into(bank.restore_adaptation):
            log.info("adapted state loaded from %s: %s", config.state_file, self.roll_model())

    def save_adapted(self) -> bool:
        """Write what the estimators learnt to the state file (if there is one, and it was
        not refused at start and left in place: `StateFile`)."""
        config, gateway, state_file = self.config, self.gateway, self._state_file
        bank = adaptive(gateway.bank) if gateway else None
        if state_file is None or bank is None or not config.estimator.adapt:
            return False
        return state_file.save(bank.adaptation_state())

    def roll_model(self) -> str:
        """Which roll model the estimators use, for the log: adapted or the vehicle file's."""
        bank = adaptive(self.gateway.bank if self.gateway else None)
        return "the vehicle file's" if bank is None else bank.roll_choice.describe()

    def _shutdown(self) -> None:
        if self.link is not None:
            self.link.stop()
        if self.out_link is not None:
            self.out_link.stop()
        self.running.clear()

    def _reload_config(self) -> bool:
        """Read the config file anew and build its gateway into `_next`; False if refused.

        Both happen before anything running is touched, so a refusal changes nothing.
        """
        if self.config_path is None:
            log.warning("SIGHUP: no config file to reload; restarting with the defaults")
        try:
            config = with_bus(load_config(self.config_path), **self.bus_overrides)
            self._next = (config, self._make_gateway(config))
        except ConfigError as exc:
            log.error("SIGHUP: config not reloaded, keeping the running one: %s", exc)
            return False
        except Exception:  # a bug in validation must not end the daemon either
            log.exception("SIGHUP: config not reloaded, keeping the running one")
            return False
        log.warning("SIGHUP: config reloaded from %s; estimators restart", config.source)
        return True

    def _loop(self) -> int:
        gateway, link, config = self.gateway, self.link, self.config
        assert gateway is not None and link is not None and self.stats is not None
        out_link = self.out_link or link
        period = config.period
        stats_every = self.stats.interval
        clock, sleep = self._clock, self._sleep
        watchdog = self.notifier.watchdog_interval
        t_start = clock()
        if self._started is None:
            self._started = t_start
        started = self._started
        next_watchdog = t_start
        last_health = last_stats = t_start
        health_before = gateway.counts_snapshot()
        last_save = t_start
        capped_before = link.drains_capped
        k = 0
        previous = t_start - period
        result = None
        self._publish("running", health_before, 0.0, 0.0, None)
        errors_logged_at = -math.inf
        restart = False
        self.running.set()
        while not self._stop.is_set():
            if self._reload.is_set():
                self._reload.clear()
                if self._reload_config():
                    restart = True
                    break
            deadline = t_start + k * period
            delay = deadline - clock()
            if delay > 0:
                # time.sleep (the default `sleep`), not Event.wait: on the bench VM it costs
                # about half the CPU per wake-up (docs/performance.md, "4 floor"); stop()
                # and signals are seen when it returns, within one period.
                sleep(delay)
                if self._stop.is_set():
                    break
            late = int((clock() - deadline) / period)
            if late > 0:
                # Skip the missed deadlines: running them back to back would only send
                # stale frames in a burst. The estimator gets the true elapsed dt.
                gateway.counts.overruns += late
                k += late
                deadline = t_start + k * period
            try:
                link.drain(deadline)
                if out_link is not link:
                    out_link.drain(deadline)
                result = gateway.step(deadline, deadline - previous)
                previous = deadline
                if result.states.restarted:
                    log.warning(
                        "the loop stalled for %.3f s (more than max_dt): estimators restarted",
                        result.dt,
                    )
                sent = [out_link.send(frame) for frame in result.frames]
                if result.bus_fault and all(sent):
                    gateway.clear_bus_fault(result)
            except Exception:
                gateway.counts.loop_errors += 1
                if clock() - errors_logged_at >= config.health_interval:
                    errors_logged_at = clock()
                    log.exception(
                        "loop iteration failed (%d so far); going on with the next step",
                        gateway.counts.loop_errors,
                    )
                k += 1
                continue
            if self.on_step is not None:
                self._observe(result)
            fatal = link.fatal or out_link.fatal
            if fatal is not None:
                log.error("exiting on bus error (exit_on_error): %s", fatal)
                self.save_adapted()
                now = clock()
                self._publish("stopped", health_before, now - last_health, now - started, result)
                return 1
            now = clock()
            if watchdog is not None and now >= next_watchdog:
                self.notifier.watchdog()
                next_watchdog = now + watchdog
            if now - last_health >= config.health_interval:
                counts = gateway.counts_snapshot()
                stale = gateway.stale_inputs()
                log.info("%s", summary(counts, health_before, now - last_health, stale))
                log.info("roll model: %s", self.roll_model())
                self.notifier.status(
                    f"bus {'up' if link.up else 'DOWN'}, stale: {','.join(stale) or 'none'}, "
                    f"rejected {counts.total_rejected()}, overruns {counts.overruns}"
                )
                self._publish("running", health_before, now - last_health, now - started, result)
                health_before, last_health, last_stats = counts, now, now
                if now - last_save >= SAVE_INTERVAL:
                    self.save_adapted()
                    last_save = now
                if link.drains_capped > capped_before:
                    log.warning(
                        "receive: %d steps left frames queued for the next one (more than "
                        "%d pending at a step)",
                        link.drains_capped - capped_before,
                        DRAIN_MAX,
                    )
                    capped_before = link.drains_capped
            elif now - last_stats >= stats_every:
                # Between health lines too: `rollcan status` current within a second.
                self._publish("running", health_before, now - last_health, now - started, result)
                last_stats = now
            k += 1
        # What came since the last step is received and counted too (not stepped): the
        # final counts cover every frame that reached the daemon before it stopped.
        now = clock()
        link.drain(now)
        self.save_adapted()
        state = "reloading" if restart else "stopped"
        self._publish(state, health_before, now - last_health, now - started, result)
        return _RESTART if restart else 0

    def _observe(self, result: StepResult) -> None:
        assert self.on_step is not None
        try:
            self.on_step(result)
        except Exception:
            log.exception("the step's observer failed: it is dropped, the gateway runs on")
            self.on_step = None

    def _publish(
        self, state: str, before: Counts, interval: float, uptime: float, result: StepResult | None
    ) -> None:
        """Write the stats file(s) with the counts now; log the summary when stopping."""
        gateway, link, stats = self.gateway, self.link, self.stats
        assert gateway is not None and link is not None and stats is not None
        last = None
        if result is not None:
            last = states_dict(result.states, int(result.faults), result.bus_fault)
        data = stats.build(
            state,
            gateway.counts_snapshot(),
            before,
            interval,
            uptime,
            stale=gateway.stale_inputs(),
            bus_up=link.up,
            last_step=last,
            drains_capped=link.drains_capped,
        )
        stats.write(data)
        if state == "stopped":
            log.info("%s", stop_summary(data))


def run(
    config_path: str | Path | None = None,
    *,
    interface: str | None = None,
    channel: str | None = None,
    bitrate: int | None = None,
    exit_on_error: bool | None = None,
    on_step: Callable[[StepResult], None] | None = None,
) -> int:
    """`rollcan run`: load the config, apply command-line bus overrides, run until a signal;
    `on_step` sees each step (Daemon.on_step)."""
    overrides = {
        "interface": interface,
        "channel": channel,
        "bitrate": bitrate,
        "exit_on_error": exit_on_error,
    }
    try:
        config = with_bus(load_config(config_path), **overrides)
    except ConfigError as exc:
        log.error("%s", exc)
        return 2
    daemon = Daemon(config, config_path=config_path, bus_overrides=overrides, on_step=on_step)
    daemon.install_signal_handlers()
    return daemon.run()
