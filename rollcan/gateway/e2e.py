"""End-to-end protection of a CAN payload: a CRC byte and an alive counter.

The CRC of a message covers every payload byte except the CRC byte itself, in order,
followed by one data-ID byte when the message has one (the project's DBC uses the low
byte of the frame ID, so a frame that arrives under the wrong ID fails its check).
CRC polynomials come from crccheck (the library cantools uses for AUTOSAR E2E).
"""

from __future__ import annotations

from collections.abc import Callable

from crccheck.crc import Crc8Autosar, Crc8SaeJ1850

CRC_ALGORITHMS: dict[str, Callable[[bytes], int]] = {
    "crc8_sae_j1850": Crc8SaeJ1850.calc,  # poly 0x1D, init 0xFF, xorout 0xFF
    "crc8_autosar": Crc8Autosar.calc,  # poly 0x2F (CRC8H2F, AUTOSAR E2E profile 2)
}
"""Named CRC algorithms a mapping may ask for, each: bytes -> int."""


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
