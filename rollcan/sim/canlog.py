"""Encoding sensor samples into CAN frames with the project's DBC, and writing the log.

All encoding lives here, with cantools' `Message.encode`. Each input message carries an alive
counter (+1 per frame, modulo 16) and a CRC-8 SAE J1850 in byte 0 over the other bytes
and the data ID (frame ID & 0xFF), as the DBC's comments define; validity bits are 1.
Values are clipped to the signal's DBC range and rounded to its scale (quantisation).
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import can
import cantools
import numpy as np

from rollcan.gateway.e2e import apply_crc, crc_function
from rollcan.resources import project_dbc_path
from rollcan.sim.sensors import Samples

FORMATS = ("log", "asc", "blf")
"""Log formats `write_log` writes (python-can's writer is chosen by suffix)."""

CHANNEL = "can0"

_VALIDITY = {
    "STEERING": ("SteeringAngleValid",),
    "IMU_YAW_ACCEL": ("YawRateValid", "LatAccelValid", "LongAccelValid"),
    "IMU_ROLL": ("RollRateValid",),
    "WHEEL_SPEEDS": (),
}

_CRC = crc_function("crc8_sae_j1850")


def dbc_path() -> Path:
    """The project DBC (rollcan.resources)."""
    return project_dbc_path()


def load_database() -> cantools.database.can.Database:
    """The project's DBC."""
    return cantools.database.load_file(dbc_path())


def to_raw(sig: cantools.database.can.Signal, values: np.ndarray) -> np.ndarray:
    """Physical `values` clipped to the signal's DBC range and rounded to raw integers."""
    clipped = np.clip(values, float(sig.minimum), float(sig.maximum))
    return np.round((clipped - sig.offset) / sig.scale).astype(int)


def encode_frames(
    samples: dict[str, Samples], db: cantools.database.can.Database | None = None
) -> list[can.Message]:
    """CAN frames for all samples, ordered by timestamp."""
    db = db or load_database()
    frames: list[can.Message] = []
    for name, smp in samples.items():
        msg = db.get_message_by_name(name)
        counter_sig = f"{name}_COUNTER"
        crc_sig = f"{name}_CRC"
        signals = {s: msg.get_signal_by_name(s) for s in smp.signals}
        # clip and round once per array (vectorised): cantools then sees exact grid values
        raws = {s: to_raw(sig, smp.signals[s]) for s, sig in signals.items()}
        for k, ts in enumerate(smp.timestamp):
            data = {s: int(raws[s][k]) for s in signals}
            data.update({v: 1 for v in _VALIDITY[name]})
            data[counter_sig] = k % 16
            data[crc_sig] = 0
            payload = msg.encode(data, scaling=False)
            payload = apply_crc(payload, 0, _CRC, data_id=msg.frame_id & 0xFF)
            frames.append(
                can.Message(
                    timestamp=float(ts),
                    arbitration_id=msg.frame_id,
                    is_extended_id=False,
                    dlc=msg.length,
                    data=bytes(payload),
                    channel=CHANNEL,
                )
            )
    frames.sort(key=lambda m: (m.timestamp, m.arbitration_id))
    return frames


def write_log(path: Path, frames: list[can.Message]) -> None:
    """Write `frames` with python-can's writer for `path`'s suffix (.log, .asc or .blf).

    python-can's ASCWriter writes datetime.now() into its header; that line is replaced by
    the log clock's origin (1970-01-01 00:00:00) so that the same seed gives the same bytes.
    """
    suffix = path.suffix.lstrip(".")
    if suffix not in FORMATS:
        raise ValueError(f"{path}: unknown log format {suffix!r}; known: {FORMATS}")
    with can.Logger(path) as writer:
        for frame in frames:
            writer.on_message_received(frame)
    if suffix == "asc":
        first, rest = path.read_text().split("\n", 1)
        if not first.startswith("date "):
            raise RuntimeError(f"{path}: python-can's ASC header changed: {first!r}")
        origin = can.ASCWriter._format_header_datetime(can.ASCWriter, datetime(1970, 1, 1))
        path.write_text(f"date {origin}\n{rest}")
