"""The table-driven CRCs give crccheck's values (functional, not timed): e2e's CRC-8s,
checksums' CRC-16s and the CRC-8 algorithms bound to a message with each kind of data ID."""

from __future__ import annotations

import random

import numpy as np
import pytest
from crccheck.crc import Crc8Autosar, Crc8SaeJ1850, Crc16CcittFalse, Crc16Xmodem

from rollcan.gateway import checksums, e2e

LIBRARY = {"crc8_sae_j1850": Crc8SaeJ1850.calc, "crc8_autosar": Crc8Autosar.calc}


@pytest.mark.parametrize("name", sorted(e2e.CRC_ALGORITHMS))
def test_every_algorithm_matches_crccheck(name):
    assert set(LIBRARY) == set(e2e.CRC_ALGORITHMS)
    rng = random.Random(name)
    table = e2e.crc_function(name)
    payloads = [b"", b"\x00", b"\xff" * 8, b"123456789"]  # 123456789: the CRC catalogue check
    payloads += [bytes(rng.randrange(256) for _ in range(rng.randrange(65))) for _ in range(3000)]
    for data in payloads:
        assert table(data) == LIBRARY[name](data), data.hex()
        assert table(bytearray(data)) == LIBRARY[name](data)


@pytest.mark.parametrize("name", sorted(e2e.CRC_ALGORITHMS))
def test_compute_crc_skips_the_crc_byte_and_appends_the_data_id(name):
    rng = random.Random(7)
    library = LIBRARY[name]
    for _ in range(3000):
        n = rng.randrange(1, 65)
        data = bytes(rng.randrange(256) for _ in range(n))
        crc_byte = rng.randrange(n)
        data_id = rng.choice([None, rng.randrange(0x800), rng.randrange(1 << 29)])
        expected = bytearray(data)
        del expected[crc_byte]
        if data_id is not None:
            expected.append(data_id & 0xFF)
        got = e2e.compute_crc(data, crc_byte, e2e.crc_function(name), data_id)
        assert got == library(bytes(expected))
        framed = e2e.apply_crc(data, crc_byte, e2e.crc_function(name), data_id)
        assert framed[crc_byte] == got


def test_a_plain_callable_still_works():
    data = bytes(range(8))
    assert e2e.compute_crc(data, 0, Crc8SaeJ1850.calc, 0xC2) == e2e.compute_crc(
        data, 0, e2e.crc_function("crc8_sae_j1850"), 0xC2
    )


CATALOGUE_CHECK = {  # the CRC catalogue's check value: the CRC of b"123456789"
    "crc8_sae_j1850": 0x4B,
    "crc8_autosar": 0xDF,
}


@pytest.mark.parametrize("name", sorted(CATALOGUE_CHECK))
def test_table_crc8_gives_the_catalogue_check_value(name):
    assert e2e.crc_function(name)(b"123456789") == CATALOGUE_CHECK[name]


@pytest.mark.parametrize(
    ("table", "library", "check"),
    [(checksums.CCITT_FALSE, Crc16CcittFalse, 0x29B1), (checksums.XMODEM, Crc16Xmodem, 0x31C3)],
    ids=["ccitt_false", "xmodem"],
)
def test_table_crc16_matches_crccheck(table, library, check):
    """The CRC-16s of profile 5 and of Hyundai's CAN FD checksum, one table lookup a byte."""
    assert table.run(table.init, b"123456789") ^ table.xorout == check
    rng = random.Random(16)
    for _ in range(2000):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(65)))
        assert table.run(table.init, data) ^ table.xorout == library.calc(data), data.hex()


@pytest.mark.parametrize("name", sorted(LIBRARY))
@pytest.mark.parametrize("kind", ["none", "byte", "list"])
def test_bound_crc8_with_each_data_id_kind_matches_crccheck(name, kind):
    """checksums.bind's CRC-8s on random payloads, CRC byte positions and data IDs: crccheck
    over the payload without the CRC byte, then the data-ID byte (none, fixed, or the one of
    16 the counter picks)."""
    rng = random.Random(f"{name}-{kind}")
    for _ in range(500):
        length = rng.choice([8, 12, 16, 32, 64])
        data = bytearray(rng.randrange(256) for _ in range(length))
        byte = rng.randrange(length)
        field = checksums.Field(shift=8 * byte, bits=8, big_endian=False, length=length)
        ids = tuple(rng.randrange(256) for _ in range(16))
        data_id = {"none": None, "byte": ids[0], "list": ids}[kind]
        counter = rng.randrange(16)
        p = checksums.bind(name, rng.randrange(0x800), field, data_id)
        expected = bytearray(data)
        del expected[byte]
        if kind != "none":
            expected.append(ids[counter] if kind == "list" else ids[0])
        assert p.compute(data, counter) == LIBRARY[name](bytes(expected))
        framed = p.apply(data, counter)
        assert framed[byte] == LIBRARY[name](bytes(expected)) and p.ok(framed, counter)


@pytest.mark.parametrize("name", sorted(LIBRARY))
@pytest.mark.parametrize("kind", ["none", "byte", "list"])
def test_the_block_form_of_a_bound_crc8_is_crcchecks_on_every_row(name, kind):
    """Protection.compute_block (the columnar replay's CRC) on random rows, CRC byte
    positions and data IDs: crccheck's value for each row, as `compute` gives it."""
    rng = np.random.default_rng(len(name) + 3 * len(kind))
    for length in (1, 4, 8, 12, 64):
        rows = rng.integers(0, 256, size=(300, length), dtype=np.uint8)
        counters = rng.integers(0, 16, size=300)
        byte = int(rng.integers(length))
        field = checksums.Field(shift=8 * byte, bits=8, big_endian=False, length=length)
        ids = tuple(int(i) for i in rng.integers(0, 256, size=16))
        data_id = {"none": None, "byte": ids[0], "list": ids}[kind]
        p = checksums.bind(name, 0x1A5, field, data_id)
        assert p.compute_block is not None
        got = p.compute_block(rows, counters).tolist()
        for row, counter, value in zip(rows, counters.tolist(), got, strict=True):
            expected = bytearray(row.tobytes())
            del expected[byte]
            if kind != "none":
                expected.append(ids[counter] if kind == "list" else ids[0])
            assert value == LIBRARY[name](bytes(expected)) == p.compute(row.tobytes(), counter)


def test_only_the_table_crc8s_have_a_block_form():
    with_block = {n for n, a in checksums.ALGORITHMS.items() if a.build_block is not None}
    assert with_block == {"crc8_sae_j1850", "crc8_autosar", "autosar_p02", "vw_mqb", "chrysler"}
