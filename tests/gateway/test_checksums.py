"""Every named checksum against known answers and against a peer on random payloads.

Known answers: autosar-e2e's test vectors for AUTOSAR E2E profiles 1, 2, 5 and 11, frames
recorded on real cars that opendbc's tests keep (VW MQB LWI_01, ESP_02, ESP_21: every
counter value) and opendbc's Honda checksums of an 11- and a 29-bit ID. opendbc's tests
hold none for Toyota, Subaru, Chrysler, VW PQ or Hyundai CAN FD: those, like the rest, are
checked against a peer on random payloads: cantools' autosar.end_to_end (profiles 2, 5),
autosar-e2e (1, 2, 5, 11) and opendbc's checksum functions (the makers' algorithms).
"""

from __future__ import annotations

import random
from pathlib import Path

import e2e as autosar_e2e
import pytest
from cantools.autosar import end_to_end as cantools_e2e
from opendbc.car.chrysler.chryslercan import chrysler_checksum
from opendbc.car.honda.hondacan import honda_checksum
from opendbc.car.hyundai.hyundaicanfd import hkg_can_fd_checksum
from opendbc.car.subaru.subarucan import subaru_checksum
from opendbc.car.toyota.toyotacan import toyota_checksum
from opendbc.car.volkswagen.mqbcan import (
    VOLKSWAGEN_MQB_MEB_CONSTANTS,
    volkswagen_mqb_meb_checksum,
    xor_checksum,
)

from rollcan.gateway.checksums import ALGORITHMS, Field, bind

BYTE0 = Field(shift=0, bits=8, big_endian=False, length=8)


def byte_field(byte: int, length: int = 8) -> Field:
    return Field(shift=8 * byte, bits=8, big_endian=False, length=length)


def payloads(n: int, length: int = 8, seed: int = 1) -> list[bytearray]:
    rng = random.Random(seed)
    return [bytearray(rng.randrange(256) for _ in range(length)) for _ in range(n)]


P1_VECTORS = [  # (mode, payload after protect) for data ID 0x123 over zeros, counter 0 / 1
    ("autosar_p01", "cc00000000000000", "9101000000000000"),
    ("autosar_p01_alt", "ce00000000000000", "0201000000000000"),
    ("autosar_p01_low", "ce00000000000000", "9301000000000000"),
    ("autosar_p01_nibble", "2a10000000000000", "7711000000000000"),
    ("autosar_p11", "cc00000000000000", "9101000000000000"),
    ("autosar_p11_nibble", "2a10000000000000", "7711000000000000"),
]


@pytest.mark.parametrize(("name", "first", "second"), P1_VECTORS)
def test_profiles_1_and_11_known_answers(name: str, first: str, second: str) -> None:
    p = bind(name, 0x123, BYTE0, 0x123)
    for expected in (first, second):
        frame = bytes.fromhex(expected)
        assert p.compute(frame, frame[1] & 0xF) == frame[0]
        assert p.ok(frame, frame[1] & 0xF)
        assert not p.ok(bytes([frame[0] ^ 1]) + frame[1:], frame[1] & 0xF)


def test_profile_2_known_answers() -> None:
    zeros = bind("autosar_p02", 0, BYTE0, tuple([0] * 16))
    assert zeros.compute(bytes.fromhex("0001000000000000"), 1) == 0x45
    ids = bind("autosar_p02", 0, BYTE0, tuple(range(16)))
    assert ids.compute(bytes(range(8))[:1] + b"\x02" + bytes(range(2, 8)), 2) == 0xBC
    assert ids.compute(bytes(range(8)), 1) == 0x61
    step = bind("autosar_p02", 0, BYTE0, tuple(range(1, 17)))
    answers = bytes.fromhex("1b98310d189b65081d9e370b1e9dcd0e")
    for k, answer in enumerate(answers, start=1):
        frame = bytearray(8)
        frame[1] = k % 16
        assert step.compute(frame, k % 16) == answer


def test_profile_5_known_answers() -> None:
    p = bind("autosar_p05", 0, Field(0, 16, False, 8), 0x1234)
    assert p.apply(bytes(8), 0) == bytes.fromhex("1cca000000000000")
    assert p.apply(bytes.fromhex("0000010000000000"), 1) == bytes.fromhex("cf8d010000000000")


VW_MQB_RECORDED = {  # opendbc's tests: frames recorded on a car, one for each counter value
    "LWI_01": (
        0x86,
        [
            "6b00bd0000000000", "ee010a0000000000", "d802a90000000000", "0303bea212000000",
            "7b04312003000000", "8b05e28509000000", "6306132100000000", "6607050000000000",
            "49080d0000000000", "5f097e6001000000", "af0a722000000000", "590b1b0000000000",
            "a80c060000000000", "bc0d722000000000", "f90e0f0000000000", "600f62c000000000",
        ],
    ),
    "ESP_02": (
        0x101,
        [
            "f2007effa12a4000", "d3017d00a20c0200", "03027a06a2494200", "fd0370fba1de0000",
            "8e047bf7a1d20100", "0f057dfda1314000", "b6067d01a20a4000", "e8077efda1124000",
            "74087a01a2400100", "e3098100a2b50100", "ab0a7409a29f4200", "f30b8012a2940000",
            "880c7f07a2460000", "6f0d7fffa1534000", "380e73d6a16a4000", "490f8512a2f60100",
        ],
    ),
    "ESP_21": (  # one data ID per counter value
        0xFD,
        [
            "66d01f8045050000", "87d11f8052050000", "cdd21f8050060000", "fdd31f8035020000",
            "fad41f8022050000", "fdd51f8084040000", "2ed61f80f0030000", "9fd71f8000000000",
            "1ed81f80b3030000", "61d91f806d050000", "44da1f8047020000", "86db1f803a020000",
            "39dc1f80cb010000", "19dd1f8000000000", "8cde1f80ba040000", "fbdf1f8046000000",
        ],
    ),
}  # fmt: skip


@pytest.mark.parametrize("dbc_name", sorted(VW_MQB_RECORDED))
def test_vw_mqb_on_frames_recorded_on_a_car(dbc_name: str) -> None:
    frame_id, frames = VW_MQB_RECORDED[dbc_name]
    p = bind("vw_mqb", frame_id, BYTE0, tuple(VOLKSWAGEN_MQB_MEB_CONSTANTS[frame_id]))
    assert sorted(bytes.fromhex(f)[1] & 0xF for f in frames) == list(range(16))
    for hexed in frames:
        frame = bytes.fromhex(hexed)
        assert p.ok(frame, frame[1] & 0xF), (dbc_name, hexed)
        if len(set(VOLKSWAGEN_MQB_MEB_CONSTANTS[frame_id])) > 1:  # the data ID is the counter's
            assert not p.ok(frame, (frame[1] + 1) & 0xF)


@pytest.mark.parametrize(
    ("frame_id", "answers"),
    [(0x33D, [11, 10, 9, 8]), (0x33DA, [4, 3, 2, 1])],
    ids=["LKAS_HUD", "LKAS_HUD_A"],
)
def test_honda_known_answers_of_an_11_and_a_29_bit_id(frame_id: int, answers: list) -> None:
    """opendbc's Honda test: LKAS_HUD (0x33D) and LKAS_HUD_A (0x33DA) with LKAS_READY,
    LKAS_STATE_CHANGE, STEERING_REQUIRED and SOLID_LANES set (payload 41 05 00 00, then the
    2-bit counter and the 4-bit checksum in the last byte), counters 0 to 3."""
    honda = bind("honda", frame_id, Field(shift=0, bits=4, big_endian=True, length=5), None)
    for counter, answer in enumerate(answers):
        frame = bytes.fromhex("41050000") + bytes([counter << 4 | answer])
        assert honda.compute(frame, counter) == answer
        assert honda.ok(frame, counter)


def test_crc8_data_id_none_byte_and_list() -> None:
    frame = bytearray(bytes.fromhex("00112233445566ff"))
    none = bind("crc8_sae_j1850", 0x2A, byte_field(7), None)
    byte = bind("crc8_sae_j1850", 0x2A, byte_field(7), 0x2A)
    assert none.compute(frame, 0) != byte.compute(frame, 0)
    ids = tuple(range(0x30, 0x40))
    listed = bind("crc8_autosar", 0x2A, byte_field(7), ids)
    fixed = bind("crc8_autosar", 0x2A, byte_field(7), 0x35)
    assert listed.compute(frame, 5) == fixed.compute(frame, 5)
    assert listed.compute(frame, 6) != fixed.compute(frame, 5) or ids[6] == 0x35


def test_profiles_against_cantools_and_autosar_e2e_on_random_payloads() -> None:
    ids = tuple(random.Random(2).randrange(256) for _ in range(16))
    p2 = bind("autosar_p02", 0, BYTE0, ids)
    p5 = bind("autosar_p05", 0, Field(0, 16, False, 8), 0xBEEF)
    p1 = {m: bind(f"autosar_p01{s}", 0x3A5, BYTE0, 0x3A5) for m, s in _P1_MODES.items()}
    p11 = bind("autosar_p11", 0x3A5, BYTE0, 0x3A5)
    for data in payloads(300):
        counter = data[1] & 0xF
        expected = cantools_e2e.compute_profile2_crc(bytes(data), ids[counter])
        assert p2.compute(data, counter) == expected
        peer = bytearray(data)
        autosar_e2e.p02.e2e_p02_protect(peer, bytes(ids), increment_counter=False)
        assert p2.compute(data, counter) == peer[0]
        assert p5.compute(data, data[2]) == cantools_e2e.compute_profile5_crc(bytes(data), 0xBEEF)
        peer = bytearray(data)
        autosar_e2e.p05.e2e_p05_protect(peer, 0xBEEF, increment_counter=False)
        assert p5.apply(data, data[2]) == peer
        for mode, protection in p1.items():
            peer = bytearray(data)
            if mode == autosar_e2e.p01.E2E_P01_DATAID_NIBBLE:
                peer[1] = (peer[1] & 0x0F) | ((0x3A5 >> 4) & 0xF0)
            autosar_e2e.p01.e2e_p01_protect(peer, 0x3A5, data_id_mode=mode, increment_counter=False)
            assert protection.compute(peer, peer[1] & 0xF) == peer[0], mode
        peer = bytearray(data)
        autosar_e2e.p11.e2e_p11_protect(
            peer, 0x3A5, data_id_mode=autosar_e2e.p11.E2E_P11_DATAID_BOTH, increment_counter=False
        )
        assert p11.compute(peer, peer[1] & 0xF) == peer[0]


_P1_MODES = {
    autosar_e2e.p01.E2E_P01_DATAID_BOTH: "",
    autosar_e2e.p01.E2E_P01_DATAID_ALT: "_alt",
    autosar_e2e.p01.E2E_P01_DATAID_LOW: "_low",
    autosar_e2e.p01.E2E_P01_DATAID_NIBBLE: "_nibble",
}


class _Sig:
    """What opendbc's checksum functions read of a signal (the XOR's checksum byte)."""

    def __init__(self, start_bit: int) -> None:
        self.start_bit = start_bit


def test_makers_checksums_against_opendbc_on_random_payloads() -> None:
    rng = random.Random(3)
    for data in payloads(300):
        frame_id = rng.randrange(0x800)
        ext_id = rng.randrange(0x800, 0x20000000)
        counter = data[1] & 0xF
        consts = VOLKSWAGEN_MQB_MEB_CONSTANTS[0x86]
        cases = [
            ("vw_mqb", frame_id, BYTE0, None, volkswagen_mqb_meb_checksum(0x7FF, None, data)),
            ("vw_mqb", 0x86, BYTE0, tuple(consts), volkswagen_mqb_meb_checksum(0x86, None, data)),
            ("vw_pq", frame_id, byte_field(3), None, xor_checksum(frame_id, _Sig(24), data)),
            ("toyota", frame_id, byte_field(7), None, toyota_checksum(frame_id, None, data)),
            ("toyota", ext_id, byte_field(7), None, toyota_checksum(ext_id, None, data)),
            ("subaru", frame_id, BYTE0, None, subaru_checksum(frame_id, None, data)),
            ("chrysler", frame_id, byte_field(7), None, chrysler_checksum(frame_id, None, data)),
        ]
        honda = Field(shift=0, bits=4, big_endian=True, length=8)  # 3|4@0+: the last nibble
        for fid in (frame_id, ext_id):
            cases.append(("honda", fid, honda, None, honda_checksum(fid, None, data)))
        for name, fid, field, data_id, expected in cases:
            assert bind(name, fid, field, data_id).compute(data, counter) == expected, name


@pytest.mark.parametrize("length", [8, 16, 24, 32, 64])
def test_hyundai_canfd_against_opendbc(length: int) -> None:
    field = Field(shift=0, bits=16, big_endian=False, length=length)
    for data in payloads(100, length, seed=length):
        for frame_id in (0xA0, 0x125, 0x1CF):
            expected = hkg_can_fd_checksum(frame_id, None, data)
            assert bind("hyundai_canfd", frame_id, field, None).compute(data, 0) == expected


def test_every_algorithm_is_tested_here() -> None:
    source = Path(__file__).read_text()
    assert all(f'"{name}' in source for name in ALGORITHMS)
