"""The benchmark's vectorised log generator writes what cantools and crccheck would write."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from crccheck.crc import Crc8SaeJ1850

from rollcan.gateway import e2e
from rollcan.gateway.config import load_config
from rollcan.gateway.step import Gateway

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import bench_log


def test_table_crc_rows_match_crccheck():
    rng = np.random.default_rng(0)
    rows = rng.integers(0, 256, size=(2000, 9), dtype=np.uint8)
    got = bench_log.crc8_sae_j1850_rows(rows)
    assert [int(v) for v in got] == [Crc8SaeJ1850.calc(bytes(r)) for r in rows]


def test_payloads_are_cantools_encodings_with_valid_e2e(tmp_path):
    _, db = bench_log.bench_database(tmp_path)
    traffic = bench_log.make_traffic(db, 3.0)
    crc = e2e.crc_function("crc8_sae_j1850")
    for msg in bench_log.messages(traffic):
        message = db.get_message_by_frame_id(msg.arbitration_id)
        raw = message.decode(msg.data, scaling=False, decode_choices=False)
        again = bytearray(message.encode(raw, scaling=False, strict=True))
        if message.name in bench_log.MAPPED_RATES:
            again = e2e.apply_crc(again, 0, crc, message.frame_id & 0xFF)
        assert bytes(again) == bytes(msg.data), message.name


def test_the_gateway_accepts_every_mapped_frame_at_the_dbc_rates(tmp_path):
    _, db = bench_log.bench_database(tmp_path)
    traffic = bench_log.make_traffic(db, 5.0)
    gw = Gateway(load_config(None))
    for msg in bench_log.messages(traffic):
        gw.on_frame(msg, msg.timestamp)
    counts = gw.counts
    assert counts.total_rejected() == 0 and not counts.signal_rejected
    assert dict(counts.decoded_by_message) == {
        name: int(rate * 5.0) for name, rate in bench_log.MAPPED_RATES.items()
    }
    assert counts.ignored == len(traffic) - int(traffic.mapped.sum())
    assert abs(len(traffic) / 5.0 - 2000) < 1
    inputs, stale = gw.store.snapshot(traffic.t[-1] + 1.7e9)
    assert not stale and 16 < inputs.wheel_fl < 28.5 and abs(inputs.ay_m) < 8
