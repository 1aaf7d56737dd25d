"""Checksum and E2E algorithms by name, each bound to one message's checksum field.

An algorithm computes the value of a message's checksum signal from the payload, the
frame ID, the alive counter and a data ID. `ALGORITHMS` holds them by the name a config
gives in `crc_algorithm`; `bind` turns one into a `Protection` for one message.

Two families. CRCs skip the checksum field's bytes (it must be whole bytes) and run over
the rest in order, then the data ID: CRC-8 SAE J1850 and CRC-8H2F ("AUTOSAR") with no
data ID, a fixed byte or 16 IDs indexed by the counter; AUTOSAR E2E profiles 1 and 11
(CRC-8 SAE J1850 started from 0 over the 16-bit data ID first), 2 (CRC-8H2F, one of 16
IDs per counter value) and 5 (CRC-16 CCITT-FALSE, data ID low then high byte); VW MQB/MEB
(profile 2 with the per-ID constants opendbc lists), Chrysler (CRC-8 SAE J1850, no data
ID), Hyundai/Kia CAN FD (CRC-16 XMODEM, then the ID's two low bytes, then a constant by
length). Sums run over the payload with the checksum field zeroed: Toyota, Subaru,
Honda (4-bit nibble sum) and VW PQ (XOR).

The CRCs use 256-entry tables (`e2e.TableCrc8`, `TableCrc16`): one lookup per byte on the
hot path. The table CRC-8s also have a block form (`Protection.compute_block`: the same
CRC over the rows of an array of payloads, for the columnar replay).
tests/gateway/test_checksums.py checks every algorithm against cantools, autosar-e2e or
opendbc on random payloads, and against known answers where published ones exist
(autosar-e2e's for the profiles, opendbc's for VW MQB and Honda).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from crccheck.crc import Crc8Autosar, Crc8SaeJ1850

from rollcan.gateway.e2e import TableCrc8

DataId = int | tuple[int, ...] | None
"""None: no data ID; an int; or 16 IDs, the one at the counter's value used."""

Compute = Callable[[bytes | bytearray, int], int]
"""compute(payload, counter) -> the checksum field's value."""

BlockCompute = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""compute_block(payloads, counters) -> each row's checksum field value: `Compute` over the
rows of a uint8 array (frames x payload bytes) and their alive counters (int64)."""


class TableCrc16:
    """A non-reflected CRC-16 by table: poly, initial value, output XOR."""

    __slots__ = ("init", "table", "xorout")

    def __init__(self, poly: int, init: int, xorout: int = 0) -> None:
        table = []
        for byte in range(256):
            reg = byte << 8
            for _ in range(8):
                reg = ((reg << 1) ^ poly) & 0xFFFF if reg & 0x8000 else (reg << 1) & 0xFFFF
            table.append(reg)
        self.table = tuple(table)
        self.init, self.xorout = init, xorout

    def run(self, reg: int, data: Sequence[int]) -> int:
        """The register after `data`, from `reg` (no output XOR)."""
        table = self.table
        for byte in data:
            reg = ((reg << 8) & 0xFFFF) ^ table[(reg >> 8) ^ byte]
        return reg


J1850 = TableCrc8(Crc8SaeJ1850)  # poly 0x1D, init 0xFF, xorout 0xFF
H2F = TableCrc8(Crc8Autosar)  # poly 0x2F, init 0xFF, xorout 0xFF
CCITT_FALSE = TableCrc16(0x1021, 0xFFFF)  # AUTOSAR's CRC-16 (profile 5)
XMODEM = TableCrc16(0x1021, 0x0000)

HYUNDAI_CANFD_XOR = {8: 0x5F29, 16: 0x041D, 24: 0x819D, 32: 0x9F5B}
"""The output XOR of the Hyundai/Kia CAN FD checksum by payload length (opendbc's)."""


@dataclass(frozen=True, slots=True)
class Field:
    """Where the checksum signal sits: `shift` and `bits` in the payload read as an int
    (little-endian for Intel signals, big-endian for Motorola), `length` bytes."""

    shift: int
    bits: int
    big_endian: bool
    length: int

    @property
    def byte_range(self) -> range | None:
        """The payload bytes the field fills, or None if it is not whole bytes."""
        if self.shift % 8 or self.bits % 8:
            return None
        first = self.shift // 8
        if self.big_endian:  # byte k of the payload is bits 8 (length - 1 - k) of the int
            return range(self.length - first - self.bits // 8, self.length - first)
        return range(first, first + self.bits // 8)

    def _int(self, data: bytes | bytearray) -> int:
        return int.from_bytes(data, "big" if self.big_endian else "little")

    def read(self, data: bytes | bytearray) -> int:
        """The field's raw value in `data`."""
        return (self._int(data) >> self.shift) & ((1 << self.bits) - 1)

    def write(self, data: bytes | bytearray, value: int) -> bytearray:
        """A copy of `data` with the field set to `value`."""
        mask = ((1 << self.bits) - 1) << self.shift
        word = (self._int(data) & ~mask) | ((value << self.shift) & mask)
        return bytearray(word.to_bytes(len(data), "big" if self.big_endian else "little"))


@dataclass(frozen=True, slots=True)
class Binding:
    """What an algorithm is bound to: the message's frame ID, checksum field, data ID."""

    frame_id: int
    field: Field
    data_id: DataId


@dataclass(frozen=True, slots=True)
class Algorithm:
    """A named checksum. `bits`: the field's length it needs; `whole_bytes`: the field
    must be whole bytes (it is skipped); `data_id`: which data IDs it takes (a subset of
    "none", "byte", "list", "word" for 0..65535), `default_data_id` when none is given
    ("frame": the frame ID's low byte); `needs_counter`: it reads the alive counter;
    `build_block`: the same checksum over arrays of payloads (`BlockCompute`), where it
    has that form (the table CRC-8s), else None."""

    name: str
    build: Callable[[Binding], Compute]
    bits: int = 8
    whole_bytes: bool = True
    data_id: frozenset[str] = frozenset({"none"})
    default_data_id: str = "none"
    needs_counter: bool = False
    build_block: Callable[[Binding], BlockCompute] | None = None


def _id_bytes(frame_id: int) -> list[int]:
    """The frame ID's nonzero-length little-endian bytes, as Toyota and Subaru sum them."""
    out = []
    while frame_id:
        out.append(frame_id & 0xFF)
        frame_id >>= 8
    return out


def _kept(binding: Binding) -> Callable[[bytes | bytearray], bytes]:
    """payload -> the payload without the checksum field's bytes."""
    skip = binding.field.byte_range
    assert skip is not None
    lo, hi = skip.start, skip.stop
    return lambda data: bytes(data[:lo]) + bytes(data[hi:])


def _crc8_skip(binding: Binding) -> int:
    """The byte a CRC-8 skips: its field's."""
    byte_range = binding.field.byte_range
    assert byte_range is not None
    return byte_range.start


def _crc8(table: TableCrc8) -> Callable[[Binding], Compute]:
    """A table CRC-8 over the payload without its field, then the data ID (16 of them:
    the one at the alive counter's value)."""

    def build(binding: Binding) -> Compute:
        did, skip, skipping = binding.data_id, _crc8_skip(binding), table.skipping
        if isinstance(did, tuple):
            ids = did
            return lambda data, counter: skipping(data, skip, ids[counter & 0xF])
        return lambda data, counter: skipping(data, skip, did)

    return build


def _crc8_block(table: TableCrc8) -> Callable[[Binding], BlockCompute]:
    """`_crc8`'s checksum over the rows of an array (`TableCrc8.skipping_block`)."""

    def build(binding: Binding) -> BlockCompute:
        did, skip, skipping = binding.data_id, _crc8_skip(binding), table.skipping_block
        if isinstance(did, tuple):
            ids = np.array(did, dtype=np.int64)
            return lambda rows, counter: skipping(rows, skip, ids[counter & 0xF])
        return lambda rows, counter: skipping(rows, skip, did)

    return build


def _profile1(mode: str) -> Callable[[Binding], Compute]:
    """AUTOSAR E2E profile 1 / 11: CRC-8 SAE J1850 from 0 (no output XOR) over the data
    ID's bytes by `mode`, then the payload without the CRC byte."""

    def build(binding: Binding) -> Compute:
        did = binding.data_id
        assert isinstance(did, int)
        lo, hi = did & 0xFF, (did >> 8) & 0xFF
        kept, table = _kept(binding), J1850.table

        def compute(data: bytes | bytearray, counter: int) -> int:
            reg = 0
            if mode == "both":
                ids: tuple[int, ...] = (lo, hi)
            elif mode == "alt":
                ids = (hi,) if counter & 1 else (lo,)
            elif mode == "nibble":  # the high byte's low nibble travels in the payload
                ids = (lo, 0)
            else:
                ids = (lo,)
            for byte in (*ids, *kept(data)):
                reg = table[reg ^ byte]
            return reg

        return compute

    return build


def _profile5(binding: Binding) -> Compute:
    did = binding.data_id
    assert isinstance(did, int)
    kept, run = _kept(binding), CCITT_FALSE.run
    tail = (did & 0xFF, (did >> 8) & 0xFF)
    return lambda data, counter: run(run(0xFFFF, kept(data)), tail)


def _hyundai_canfd(binding: Binding) -> Compute:
    kept, run = _kept(binding), XMODEM.run
    tail = (binding.frame_id & 0xFF, (binding.frame_id >> 8) & 0xFF)
    xorout = HYUNDAI_CANFD_XOR.get(binding.field.length, 0)
    return lambda data, counter: run(run(0, kept(data)), tail) ^ xorout


def _zeroed(binding: Binding) -> Callable[[bytes | bytearray], bytes | bytearray]:
    field = binding.field
    return lambda data: field.write(data, 0)


def _toyota(binding: Binding) -> Compute:
    zeroed, base = _zeroed(binding), binding.field.length + sum(_id_bytes(binding.frame_id))
    return lambda data, counter: (base + sum(zeroed(data))) & 0xFF


def _subaru(binding: Binding) -> Compute:
    zeroed, base = _zeroed(binding), sum(_id_bytes(binding.frame_id))
    return lambda data, counter: (base + sum(zeroed(data))) & 0xFF


def _xor(binding: Binding) -> Compute:
    zeroed = _zeroed(binding)

    def compute(data: bytes | bytearray, counter: int) -> int:
        out = 0
        for byte in zeroed(data):
            out ^= byte
        return out

    return compute


def _honda(binding: Binding) -> Compute:
    zeroed = _zeroed(binding)
    frame_id = binding.frame_id
    base, addr = 0, frame_id
    while addr:
        base += addr & 0xF
        addr >>= 4
    extended = 3 if frame_id > 0x7FF else 0

    def compute(data: bytes | bytearray, counter: int) -> int:
        s = base
        for byte in zeroed(data):
            s += (byte & 0xF) + (byte >> 4)
        return (8 - s + extended) & 0xF

    return compute


_CRC8_IDS = frozenset({"none", "byte", "list"})


def _table_crc8(
    name: str,
    table: TableCrc8,
    data_id: frozenset[str] = frozenset({"none"}),
    default_data_id: str = "none",
    needs_counter: bool = False,
) -> Algorithm:
    """A table CRC-8 algorithm: its per-frame and block forms side by side."""
    return Algorithm(
        name,
        _crc8(table),
        data_id=data_id,
        default_data_id=default_data_id,
        needs_counter=needs_counter,
        build_block=_crc8_block(table),
    )


ALGORITHMS: dict[str, Algorithm] = {
    a.name: a
    for a in (
        _table_crc8("crc8_sae_j1850", J1850, data_id=_CRC8_IDS, default_data_id="frame"),
        _table_crc8("crc8_autosar", H2F, data_id=_CRC8_IDS, default_data_id="frame"),
        Algorithm("autosar_p01", _profile1("both"), data_id=frozenset({"word"})),
        Algorithm(
            "autosar_p01_alt", _profile1("alt"), data_id=frozenset({"word"}), needs_counter=True
        ),
        Algorithm("autosar_p01_low", _profile1("low"), data_id=frozenset({"word"})),
        Algorithm("autosar_p01_nibble", _profile1("nibble"), data_id=frozenset({"word"})),
        _table_crc8("autosar_p02", H2F, data_id=frozenset({"list"}), needs_counter=True),
        Algorithm("autosar_p05", _profile5, bits=16, data_id=frozenset({"word"})),
        Algorithm("autosar_p11", _profile1("both"), data_id=frozenset({"word"})),
        Algorithm("autosar_p11_nibble", _profile1("nibble"), data_id=frozenset({"word"})),
        _table_crc8("vw_mqb", H2F, data_id=frozenset({"none", "list"})),
        Algorithm("vw_pq", _xor, whole_bytes=False),
        _table_crc8("chrysler", J1850),
        Algorithm("toyota", _toyota, whole_bytes=False),
        Algorithm("subaru", _subaru, whole_bytes=False),
        Algorithm("honda", _honda, bits=4, whole_bytes=False),
        Algorithm("hyundai_canfd", _hyundai_canfd, bits=16),
    )
}
"""Every checksum a mapping may name in `crc_algorithm`."""


def data_id_kind(value: DataId) -> str:
    """Which kind of data ID `value` is: "none", "byte", "word" or "list"."""
    if value is None:
        return "none"
    if isinstance(value, tuple):
        return "list"
    return "byte" if value <= 0xFF else "word"


@dataclass(frozen=True, slots=True)
class Protection:
    """One message's checksum: `compute(data, counter)`, `read(data)`, `apply(...)`."""

    algorithm: str
    binding: Binding
    compute: Compute
    byte: int | None
    """The field's byte when it is one whole byte (the fast read), else None."""
    compute_block: BlockCompute | None = None
    """`compute` over arrays of payloads and counters, where the algorithm has that form."""

    def read(self, data: bytes | bytearray) -> int:
        """The checksum the frame carries."""
        return data[self.byte] if self.byte is not None else self.binding.field.read(data)

    def ok(self, data: bytes | bytearray, counter: int) -> bool:
        """True if the frame's checksum is right."""
        return self.read(data) == self.compute(data, counter)

    def apply(self, data: bytes | bytearray, counter: int) -> bytearray:
        """A copy of `data` with its checksum set."""
        return self.binding.field.write(data, self.compute(data, counter))


def bind(name: str, frame_id: int, field: Field, data_id: DataId) -> Protection:
    """`ALGORITHMS[name]` bound to one message (the config has checked the field)."""
    binding = Binding(frame_id, field, data_id)
    byte_range = field.byte_range
    byte = byte_range.start if byte_range is not None and len(byte_range) == 1 else None
    algorithm = ALGORITHMS[name]
    block = algorithm.build_block(binding) if algorithm.build_block is not None else None
    return Protection(name, binding, algorithm.build(binding), byte, block)
