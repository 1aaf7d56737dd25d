"""A drive's inputs as time series, decoded by the gateway's own decoder.

`read_drive(log, config)` feeds every frame of the log through `InputDecoder.decode` (the
daemon's codec, checks and counts) on the log's own stamps and keeps, per input, each
stored value (SI, as the mapping converts it) with its arrival time and valid bit, and,
per mapped message, the arrival time of each frame it decoded.

Two decoders read each frame: the gateway's, whose counts say what the daemon would
reject, and the same rules without the plausibility limit (a yaw rate in deg/s mapped as
rad/s is beyond any vehicle's: the gateway rejects it, commissioning must measure it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rollcan.gateway.config import GatewayConfig, load_database
from rollcan.gateway.counts import Counts
from rollcan.gateway.input_decoder import InputDecoder
from rollcan.offline.logfile import LogError, LogFile


@dataclass(frozen=True)
class InputSeries:
    """One input's stored values: arrival t (s), SI value, the sensor's valid bit."""

    t: np.ndarray
    value: np.ndarray
    valid: np.ndarray

    @property
    def n(self) -> int:
        """Number of values."""
        return int(self.t.size)


@dataclass
class DecodedDrive:
    """What a log held for a config: inputs, message arrivals (s), the decoder's counts."""

    series: dict[str, InputSeries]
    arrivals: dict[str, np.ndarray]
    counts: Counts
    t0: float
    t1: float
    frames: int = 0
    damage: list[dict[str, object]] = field(default_factory=list)

    @property
    def duration(self) -> float:
        """Log time covered, s."""
        return self.t1 - self.t0


def read_drive(log: str | Path, config: GatewayConfig) -> DecodedDrive:
    """Decode `log` (any format rollcan replays) with `config`'s mapping; LogError if it
    cannot be read or holds no frame."""
    db = load_database(config.dbc)
    counts = Counts()
    decoder = InputDecoder(db, config.inputs, counts)
    measuring = _unbounded(InputDecoder(db, config.inputs, Counts()))
    names = [m.name for m in config.inputs]
    t_of: dict[str, list[float]] = {n: [] for n in names}
    v_of: dict[str, list[float]] = {n: [] for n in names}
    ok_of: dict[str, list[bool]] = {n: [] for n in names}
    arrivals: dict[str, list[float]] = {s.name: [] for s in decoder.states}
    first = last = None
    with LogFile(Path(log), only=decoder.message_ids()) as reader:
        for msg in reader:
            now = float(msg.timestamp)
            first = now if first is None else min(first, now)
            last = now if last is None else max(last, now)
            decoded_before = counts.decoded
            decoder.decode(msg, now)
            if counts.decoded != decoded_before:
                state = decoder.state_of(msg.arbitration_id, bool(msg.is_extended_id))
                if state is not None:
                    arrivals[state.name].append(now)
            for value in measuring.decode(msg, now):
                t_of[value.name].append(now)
                v_of[value.name].append(value.value)
                ok_of[value.name].append(value.sensor_valid)
        frames = reader.frames + reader.skipped
        decoder.count_skipped(reader.skipped)
        damage = list(reader.report()["damage"])
    if first is None or last is None:
        raise LogError(f"{log}: no CAN frames in it")
    series = {}
    for n in names:
        t = np.asarray(t_of[n], dtype=float)
        order = np.argsort(t, kind="stable")
        series[n] = InputSeries(
            t[order],
            np.asarray(v_of[n], dtype=float)[order],
            np.asarray(ok_of[n], dtype=bool)[order],
        )
    return DecodedDrive(
        series=series,
        arrivals={k: np.sort(np.asarray(v, dtype=float)) for k, v in arrivals.items()},
        counts=counts,
        t0=first,
        t1=last,
        frames=frames,
        damage=damage,
    )


def _unbounded(decoder: InputDecoder) -> InputDecoder:
    """`decoder` with every input's plausibility limit lifted (its rules' 8th field)."""
    for state in decoder.states:
        state.inputs = tuple((*r[:7], math.inf, r[8]) for r in state.inputs)
        state.by_mux = {
            k: tuple((*r[:7], math.inf, r[8]) for r in rules) for k, rules in state.by_mux.items()
        }
    return decoder
