"""The table-driven CRC-8s give crccheck's values (functional, not timed)."""

from __future__ import annotations

import random

import pytest
from crccheck.crc import Crc8Autosar, Crc8SaeJ1850

from rollcan.gateway import e2e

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
