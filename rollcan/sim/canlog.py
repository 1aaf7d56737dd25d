"""Sensor samples -> the project DBC's input frames, and the log written with them.

The frames are the gateway's own input encoding (rollcan.gateway.input_frame_encoder, the
inverse of the decoder) on the built-in mapping of the project DBC: each message carries
its alive counter and its CRC-8 SAE J1850 as the mapping defines them, the sensors' valid
bits set, every value clipped to its signal's DBC range and rounded to its scale by
cantools' encode (the quantisation the bus gives).
"""

from __future__ import annotations

from datetime import datetime
from pathlib import Path

import can

from rollcan.files import Staged
from rollcan.gateway.config import GatewayConfig, default_config, load_database
from rollcan.gateway.input_frame_encoder import InputFrameEncoder
from rollcan.sim.sensors import Samples

FORMATS = ("log", "asc", "blf")
"""Log formats `write_log` writes (python-can's writer is chosen by suffix)."""

CHANNEL = "can0"


def encode_frames(
    samples: dict[str, Samples], config: GatewayConfig | None = None
) -> list[can.Message]:
    """CAN frames for all samples (per DBC message name), ordered by timestamp.

    `config`: the mapping to encode with (default: the built-in one of the project DBC).
    """
    config = config or default_config()
    encoder = InputFrameEncoder(load_database(config.dbc), config.inputs)
    frames: list[can.Message] = []
    for name, smp in samples.items():
        names = tuple(smp.signals)
        columns = [smp.signals[s].tolist() for s in names]  # Python floats, once per array
        for ts, *values in zip(smp.timestamp.tolist(), *columns, strict=True):
            frame = encoder.encode_signals(name, dict(zip(names, values, strict=True)), ts)
            frame.channel = CHANNEL
            frames.append(frame)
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
    with Staged() as staged:
        tmp = staged.path(path)  # the same name in a hidden folder: the writer goes by it
        with can.Logger(tmp) as writer:  # atomic: staged
            for frame in frames:
                writer.on_message_received(frame)
        if suffix == "asc":
            first, rest = tmp.read_text().split("\n", 1)
            if not first.startswith("date "):
                raise RuntimeError(f"{path}: python-can's ASC header changed: {first!r}")
            # python-can's header format, at the log clock's origin (0 ms)
            origin = datetime(1970, 1, 1).strftime(can.ASCWriter.FORMAT_DATE.format(0))
            tmp.write_text(f"date {origin}\n{rest}")  # atomic: staged
        staged.commit()
