"""`rollcan monitor`: a live view of rollcan's output frames on any bus, for benches.

It receives only ROLLCAN_STATE and ROLLCAN_WARNING (python-can filters; the names, DBC,
J1939 IDs, checksum and counter signals are the config's [output], taken from the output
encoder so that they are the ones rollcan sends with), decodes them with cantools, checks
their checksum and alive counter as a receiving ECU would, and shows roll, roll rate, v_y,
v_x, the rollover index, time to rollover, warning level, sources, fault bits, each
message's frame rate and the age of its last frame. On a terminal the view is redrawn in
place with plain ANSI escapes (cursor up, clear line); otherwise one line per refresh, for
logs and scripts. `once` prints one view as soon as both messages have been seen.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import can
from cantools.database.can import Message

from rollcan.gateway import e2e
from rollcan.gateway.buslink import bus_kwargs, open_can_bus
from rollcan.gateway.checksums import Protection
from rollcan.gateway.config import GatewayConfig, decode_numbers, load_database
from rollcan.gateway.counts import Counts
from rollcan.gateway.output_encoder import FAULT_SIGNALS, OutputEncoder

RATE_WINDOW = 1.0
"""s of frames the shown frame rate is averaged over."""

_FAULT_NAMES = {name: name.removeprefix("Fault") for name in FAULT_SIGNALS.values()}


@dataclass
class MessageView:
    """What was received of one output message; times in s of the monitor's clock."""

    message: Message
    protection: Protection
    """The checksum the output encoder sets (algorithm, field, data ID, frame ID)."""
    counter_signal: str
    frames: int = 0
    crc_errors: int = 0
    counter_errors: int = 0
    last: float | None = None
    values: dict[str, Any] = field(default_factory=dict)
    _arrivals: deque[float] = field(default_factory=deque)
    _counter: int | None = None

    def receive(self, data: bytes, now: float) -> None:
        """Decode and check one frame received at `now`."""
        self.frames += 1
        self.last = now
        self._arrivals.append(now)
        if len(data) != self.message.length:
            self.crc_errors += 1
            return
        self.values = decode_numbers(self.message, data)
        counter = int(self.values[self.counter_signal])
        if not self.protection.ok(data, counter):
            self.crc_errors += 1
        modulo = 1 << self.message.get_signal_by_name(self.counter_signal).length
        if not e2e.counter_ok(self._counter, counter, modulo):
            self.counter_errors += 1  # rollcan's encoder steps its counters by exactly 1
        self._counter = counter

    def rate(self, now: float) -> float:
        """Frames per s over the frames of the last RATE_WINDOW s (0 with fewer than two)."""
        arrivals = self._arrivals
        while arrivals and arrivals[0] < now - RATE_WINDOW:
            arrivals.popleft()
        if len(arrivals) < 2 or arrivals[-1] <= arrivals[0]:
            return 0.0
        return (len(arrivals) - 1) / (arrivals[-1] - arrivals[0])

    def age(self, now: float) -> float | None:
        """s since the last frame, None before the first."""
        return None if self.last is None else now - self.last


class OutputMonitor:
    """Decodes rollcan's two output messages; `lines(now)` is the current view."""

    def __init__(self, config: GatewayConfig) -> None:
        encoder = OutputEncoder(load_database(config.output.dbc), config.output, Counts())
        views = []
        for out in (encoder.state, encoder.warning):
            views.append(MessageView(out.message, out.protection, out.counter_signal))
        self.state, self.warning = views
        self._by_id = {
            (out.frame_id, out.is_extended_id): view
            for out, view in zip((encoder.state, encoder.warning), views, strict=True)
        }

    def can_filters(self) -> list[dict[str, Any]]:
        """python-can filters for the two output IDs."""
        return [
            {"can_id": fid, "can_mask": 0x1FFFFFFF if ext else 0x7FF, "extended": ext}
            for fid, ext in self._by_id
        ]

    def on_frame(self, msg: can.Message, now: float) -> bool:
        """Take one received frame; False if it is not one of rollcan's outputs."""
        view = self._by_id.get((msg.arbitration_id, bool(msg.is_extended_id)))
        if view is None or msg.is_remote_frame or msg.is_error_frame:
            return False
        view.receive(bytes(msg.data), now)
        return True

    @property
    def complete(self) -> bool:
        """Both messages have been received at least once."""
        return self.state.frames > 0 and self.warning.frames > 0

    def _choice(self, signal: str, value: Any) -> str:
        choices = self.warning.message.get_signal_by_name(signal).choices
        name = choices.get(int(value)) if choices else None
        return str(name if name is not None else int(value))

    def fields(self) -> dict[str, str]:
        """The shown values as text, by label."""
        s, w = self.state.values, self.warning.values
        out: dict[str, str] = {}
        if s:
            out["roll"] = _valued(s, "RollAngle", "RollAngleValid", "+7.2f", "deg")
            out["roll rate"] = _valued(s, "RollRate", "RollRateValid", "+7.2f", "deg/s")
            out["v_y"] = _valued(s, "LatVelocity", "LatVelocityValid", "+6.2f", "m/s")
            out["v_x"] = _valued(s, "LongVelocity", "LongVelocityValid", "6.1f", "m/s")
        if w:
            ttr = float(w["TimeToRollover"])
            limit = self.warning.message.get_signal_by_name("TimeToRollover").maximum
            out["level"] = self._choice("WarningLevel", w["WarningLevel"])
            out["index"] = f"{float(w['RolloverIndex']):+.3f}"
            out["ttr"] = "-" if limit is not None and ttr >= limit else f"{ttr:.2f} s"
            out["source"] = (
                f"{self._choice('PrimaryRollSource', w['PrimaryRollSource'])}/"
                f"{self._choice('PrimaryLatVelSource', w['PrimaryLatVelSource'])}"
            )
            faults = [short for name, short in _FAULT_NAMES.items() if w.get(name)]
            faults += ["Bus"] if w.get("FaultBus") else []
            out["faults"] = ",".join(faults) or "none"
            out["low speed"] = "hold" if w.get("LowSpeedHold") else "no"
        return out

    def _health(self, view: MessageView, now: float) -> str:
        age = view.age(now)
        return (
            f"{view.message.name} {view.rate(now):5.1f}/s age "
            f"{'-' if age is None else f'{age:.2f} s'} crc_err {view.crc_errors} "
            f"counter_err {view.counter_errors}"
        )

    def lines(self, now: float, source: str) -> list[str]:
        """The terminal view: a header, the values, each message's rate and age."""
        f = self.fields()
        get = f.get
        return [
            f"rollcan monitor on {source}",
            f"  roll      {get('roll', '-'):<20} roll rate {get('roll rate', '-')}",
            f"  v_y       {get('v_y', '-'):<20} v_x       {get('v_x', '-')}",
            f"  warning   {get('level', '-'):<20} index     {get('index', '-')}"
            f"   time to rollover {get('ttr', '-')}",
            f"  roll/v_y  {get('source', '-'):<20} faults    {get('faults', '-')}"
            f"   low speed {get('low speed', '-')}",
            f"  {self._health(self.state, now)}",
            f"  {self._health(self.warning, now)}",
        ]

    def line(self, now: float) -> str:
        """One line of everything, for a log or a pipe."""
        f = self.fields()
        values = " ".join(f"{k.replace(' ', '_')}={v.replace(' ', '')}" for k, v in f.items())
        return f"{values or 'no frames'} | {self._health(self.state, now)} | " + self._health(
            self.warning, now
        )


def _valued(values: dict[str, Any], name: str, valid: str, fmt: str, unit: str) -> str:
    x = float(values[name])
    text = f"{x:{fmt}} {unit}" if math.isfinite(x) else "nan"
    return text if values.get(valid) else f"{text} (invalid)"


class _Screen:
    """Redraws a block of lines in place on a terminal (ANSI cursor-up and clear-line)."""

    def __init__(self, stream: TextIO) -> None:
        self.stream = stream
        self.shown = 0

    def draw(self, lines: list[str]) -> None:
        up = f"\x1b[{self.shown}F" if self.shown else ""
        self.stream.write(up + "".join(f"{line}\x1b[K\n" for line in lines))
        self.stream.flush()
        self.shown = len(lines)


VIRTUAL_NOTE = (
    " (python-can's virtual bus joins the threads of one process only: a `rollcan run` in "
    "another process is on udp_multicast with no config, the monitor's own default)"
)


def run_monitor(
    config: GatewayConfig,
    stream: TextIO,
    *,
    duration: float | None = None,
    once: bool = False,
    refresh: float | None = None,
    bus: can.BusABC | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> int:
    """Show rollcan's outputs until interrupted, `duration` s, or (`once`) one full view.

    refresh: s between redraws (default 0.2 on a terminal, 1.0 otherwise). Returns 0 if
    rollcan's frames were seen, 1 if none came (the reason is printed).
    """
    monitor = OutputMonitor(config)
    tty = stream.isatty()
    refresh = refresh if refresh is not None else (0.2 if tty else 1.0)
    source = f"{config.bus.interface} {config.bus.channel}"
    own = bus is None
    if bus is None:
        bus = open_can_bus(
            config.bus.interface,
            config.bus.channel,
            can_filters=monitor.can_filters(),
            **bus_kwargs(config.bus),
        )
    screen = _Screen(stream) if tty else None
    start = clock()
    end = None if duration is None else start + duration
    next_draw = start + refresh
    waited = duration or 0.0  # when time runs out, the message names the time asked for
    try:
        while True:
            now = clock()
            if end is not None and now >= end:
                break
            wait = next_draw - now if end is None else min(next_draw, end) - now
            msg = bus.recv(timeout=max(wait, 0.0))
            now = clock()
            if msg is not None:
                monitor.on_frame(msg, now)
            if once and monitor.complete:
                break
            if now >= next_draw:
                next_draw = now + refresh
                if not once:
                    _show(monitor, screen, stream, now, source)
    except KeyboardInterrupt:
        waited = clock() - start
    finally:
        if own:
            bus.shutdown()
    if not (monitor.state.frames or monitor.warning.frames):
        why = VIRTUAL_NOTE if config.bus.interface == "virtual" else ""
        stream.write(f"no rollcan frames on {source} in {waited:.1f} s{why}\n")
        return 1
    if once or screen is None:
        _show(monitor, screen, stream, clock(), source)
    return 0


def _show(
    monitor: OutputMonitor, screen: _Screen | None, stream: TextIO, now: float, source: str
) -> None:
    if screen is not None:
        screen.draw(monitor.lines(now, source))
    else:
        stream.write(monitor.line(now) + "\n")
        stream.flush()
