"""End-to-end protection of a CAN payload: a CRC byte and an alive counter.

The CRC of a message covers every payload byte except the CRC byte itself, in order,
followed by one data-ID byte when the message has one (the project's DBC uses the low
byte of the frame ID, so a frame that arrives under the wrong ID fails its check).
CRC polynomials come from crccheck (the library cantools uses for AUTOSAR E2E).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from crccheck.crc import Crc8Autosar, Crc8Base, Crc8SaeJ1850


class TableCrc8:
    """A crccheck CRC-8 class as a 256-entry table, one lookup per byte.

    crccheck's calc shifts bit by bit in Python (docs/performance.md, "Notes"), paid for
    every mapped frame received and every frame sent. The table is built from the class's
    own polynomial, initial value and output XOR (its public getters), so the values are
    crccheck's (tests/equivalence/test_e2e_crc.py checks every algorithm against crccheck).
    `skipping` runs it over one payload, `skipping_block` over the rows of an array at
    once (the columnar replay's form of the same CRC).
    """

    __slots__ = ("array", "init", "library", "table", "xorout")

    def __init__(self, crc: type[Crc8Base]) -> None:
        if crc.reflect_input() or crc.reflect_output():
            raise ValueError(f"{crc.__name__}: reflected CRCs are not tabulated")
        self.library = crc.calc
        self.init: int = crc.initvalue()
        self.xorout: int = crc.xor_output()
        poly = crc.poly()
        table = []
        for byte in range(256):
            reg = byte
            for _ in range(8):
                reg = ((reg << 1) ^ poly) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
            table.append(reg)
        self.table = tuple(table)
        self.array = np.array(table, dtype=np.int64)

    def __call__(self, data: bytes | bytearray) -> int:
        """The CRC of `data`, as crccheck's calc gives it."""
        return self.skipping(data, -1, None)

    def skipping(self, data: bytes | bytearray, skip: int, data_id: int | None) -> int:
        """The CRC of `data` without byte `skip`, then `data_id & 0xFF` if given."""
        table, reg = self.table, self.init
        for i, byte in enumerate(data):
            if i != skip:
                reg = table[reg ^ byte]
        if data_id is not None:
            reg = table[reg ^ (data_id & 0xFF)]
        return reg ^ self.xorout

    def skipping_block(
        self, rows: np.ndarray, skip: int, data_id: int | np.ndarray | None
    ) -> np.ndarray:
        """`skipping` of each row of the uint8 array `rows` (frames x payload bytes), the
        data ID one for all rows or one per row (int64 per row)."""
        table = self.array
        reg = np.full(rows.shape[0], self.init, dtype=np.int64)
        for i in range(rows.shape[1]):
            if i != skip:
                reg = table[reg ^ rows[:, i]]
        if data_id is not None:
            reg = table[reg ^ (data_id & 0xFF)]
        result: np.ndarray = reg ^ self.xorout
        return result


CRC_ALGORITHMS: dict[str, Callable[[bytes], int]] = {
    "crc8_sae_j1850": TableCrc8(Crc8SaeJ1850),  # poly 0x1D, init 0xFF, xorout 0xFF
    "crc8_autosar": TableCrc8(Crc8Autosar),  # poly 0x2F (CRC8H2F, AUTOSAR E2E profile 2)
}
"""Named CRC algorithms a mapping may ask for, each: bytes -> int (crccheck's values)."""


def crc_function(name: str) -> Callable[[bytes], int]:
    """The CRC algorithm called `name`, or a ValueError listing the known ones."""
    try:
        return CRC_ALGORITHMS[name]
    except KeyError:
        known = sorted(CRC_ALGORITHMS)
        raise ValueError(f"unknown CRC algorithm {name!r}; known: {known}") from None


def compute_crc(
    payload: bytes | bytearray,
    crc_byte: int,
    algorithm: Callable[[bytes], int],
    data_id: int | None = None,
) -> int:
    """CRC over `payload` without byte `crc_byte`, then the `data_id` byte if given."""
    if isinstance(algorithm, TableCrc8):
        return algorithm.skipping(payload, crc_byte, data_id)
    data = bytearray(payload)
    del data[crc_byte]
    if data_id is not None:
        data.append(data_id & 0xFF)
    return algorithm(bytes(data))


def apply_crc(
    payload: bytes | bytearray,
    crc_byte: int,
    algorithm: Callable[[bytes], int],
    data_id: int | None = None,
) -> bytearray:
    """A copy of `payload` with its CRC byte set."""
    result = bytearray(payload)
    result[crc_byte] = compute_crc(result, crc_byte, algorithm, data_id)
    return result


def counter_ok(previous: int | None, current: int, modulo: int = 16) -> bool:
    """True if `current` follows `previous` by exactly one step of an alive counter.

    The first frame (`previous` None) is accepted; a repeated or skipped value is not.
    """
    return previous is None or current == (previous + 1) % modulo
