"""rollcan's output messages laid out as car makers lay theirs out, for opendbc's CANParser.

Each layout puts the checksum and counter where opendbc reads that maker's (signals named
CHECKSUM and COUNTER; opendbc picks the algorithm by the start of the DBC's file name)
and the project's ROLLCAN_STATE and ROLLCAN_WARNING signals in the bits left.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database.can import Database, Message, Signal

from rollcan.resources import project_dbc_path


@dataclass(frozen=True)
class Layout:
    """Where a maker puts the checksum and counter (Intel bit numbering), and the length."""

    dbc_prefix: str  # opendbc chooses the checksum by this start of the DBC's name
    algorithm: str  # rollcan's name for the same checksum
    length: int  # bytes
    checksum: tuple[int, int]  # start bit, bits
    counter: tuple[int, int]
    first_data_bit: int


LAYOUTS = {
    # Toyota: an 8-bit sum in the last byte.
    "toyota": Layout("toyota_", "toyota", 8, (56, 8), (0, 4), 4),
    # Honda: a 4-bit nibble sum in the last byte's low nibble, a 2-bit counter above it.
    "honda": Layout("honda_", "honda", 8, (56, 4), (60, 2), 0),
    # Hyundai/Kia CAN FD: CRC-16 in bytes 0-1, an 8-bit counter in byte 2, 16 bytes.
    "hyundai_canfd": Layout("hyundai_canfd_generated_", "hyundai_canfd", 16, (0, 16), (16, 8), 24),
}


def _signal(name: str, start: int, length: int, like: Signal | None = None) -> Signal:
    if like is None:
        return Signal(name, start, length, byte_order="little_endian", minimum=0,
                      maximum=(1 << length) - 1)  # fmt: skip
    return Signal(
        name,
        start,
        length,
        byte_order="little_endian",
        is_signed=like.is_signed,
        conversion=like.conversion,
        minimum=like.minimum,
        maximum=like.maximum,
        unit=like.unit,
    )


def maker_dbc(layout: Layout, folder: Path) -> Path:
    """The project's output messages in `layout`, written where opendbc finds its maker."""
    project = cantools.database.load_file(str(project_dbc_path()))
    messages = []
    for name in ("ROLLCAN_STATE", "ROLLCAN_WARNING"):
        source = project.get_message_by_name(name)
        signals = [
            _signal("CHECKSUM", *layout.checksum),
            _signal("COUNTER", *layout.counter),
        ]
        used = {b for s in signals for b in range(s.start, s.start + s.length)}
        bit = layout.first_data_bit
        for s in source.signals:
            if s.name in (f"{name}_CRC", f"{name}_COUNTER"):
                continue
            while used & set(range(bit, bit + s.length)):
                bit += 1
            signals.append(_signal(s.name, bit, s.length, s))
            used |= set(range(bit, bit + s.length))
            bit += s.length
        assert max(used) < 8 * layout.length, f"{name} does not fit {layout}"
        messages.append(
            Message(source.frame_id, name, layout.length, signals, is_fd=layout.length > 8)
        )
    path = folder / f"{layout.dbc_prefix}rollcan_outputs.dbc"
    path.write_text(Database(messages).as_dbc_string())
    return path


def output_keys(layout: Layout, dbc: Path) -> dict[str, str]:
    """The [output] table that sends rollcan's frames in `layout` (DBC written there)."""
    return {
        "dbc": str(dbc),
        "crc_algorithm": layout.algorithm,
        "crc_signal": "CHECKSUM",
        "counter_signal": "COUNTER",
    }
