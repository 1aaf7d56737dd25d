"""rollcan's own frames with a car maker's checksum and counter, checked by opendbc's CANParser.

For each maker the project's ROLLCAN_STATE and ROLLCAN_WARNING signals are laid out in an
output DBC the way that maker's messages are (the checksum and counter where opendbc reads
them, signals named CHECKSUM and COUNTER; opendbc picks the algorithm by the DBC's file
name). rollcan runs a left turn with [output] naming that algorithm and those signals;
every frame it sends passes opendbc's MessageState (checksum and counter), and opendbc
decodes the same values as cantools. A frame with one payload bit flipped does not pass.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from cantools.database.can import Database
from opendbc.can.parser import CANParser

from rollcan.gateway.config import config_from_dict, load_database
from rollcan.gateway.step import Gateway, run_frames
from tests.gateway.maker_layouts import LAYOUTS, Layout, maker_dbc, output_keys
from tests.gateway.scenario import left_turn, synthesise


def _run(folder: Path, layout: Layout) -> tuple[Database, list]:
    dbc = maker_dbc(layout, folder)
    config = config_from_dict({"output": output_keys(layout, dbc)}, "test", base_dir=folder)
    gw = Gateway(config)
    results = list(run_frames(gw, synthesise(config, left_turn, 3.0)))
    return load_database(dbc), [f for r in results for f in r.frames]


@pytest.mark.parametrize("maker", sorted(LAYOUTS))
def test_rollcan_outputs_with_a_makers_checksum_pass_opendbcs_parser(tmp_path, maker) -> None:
    layout = LAYOUTS[maker]
    db, frames = _run(tmp_path, layout)
    assert len(frames) >= 500
    dbc = str(tmp_path / f"{layout.dbc_prefix}rollcan_outputs.dbc")
    parser = CANParser(dbc, [("ROLLCAN_STATE", 100), ("ROLLCAN_WARNING", 100)], 0)
    for k, frame in enumerate(frames):
        nanos = round(frame.timestamp * 1e9) + k  # two frames a step: distinct stamps
        updated = parser.update([(nanos, [(frame.arbitration_id, bytes(frame.data), 0)])])
        assert updated == {frame.arbitration_id}, f"frame {k} failed opendbc's checks"
        name = db.get_message_by_frame_id(frame.arbitration_id).name
        decoded = db.decode_message(frame.arbitration_id, frame.data, decode_choices=False)
        for signal, value in decoded.items():
            assert parser.vl[name][signal] == pytest.approx(value, abs=1e-9), signal
    assert parser.can_valid
    assert all(len(f.data) == layout.length and f.is_fd == (layout.length > 8) for f in frames)
    # The parser does check: one payload bit flipped (a data bit, not the checksum).
    state = parser.message_states[frames[-2].arbitration_id]
    bad = bytearray(frames[-2].data)
    bad[layout.first_data_bit // 8 + 1] ^= 0x01
    assert not state.parse(int(frames[-1].timestamp * 1e9) + 10_000_000, bytes(bad))


def test_the_default_output_checksum_is_unchanged(project_config) -> None:
    """No [output] checksum keys: CRC-8 SAE J1850 over bytes 1..7 then the frame ID's low
    byte, in byte 0 (the project DBC's comment)."""
    from crccheck.crc import Crc8SaeJ1850

    gw = Gateway(project_config)
    results = list(run_frames(gw, synthesise(project_config, left_turn, 0.2)))
    frames = [f for r in results for f in r.frames]
    assert frames
    for f in frames:
        data = bytes(f.data)
        assert data[0] == Crc8SaeJ1850.calc(data[1:] + bytes([f.arbitration_id & 0xFF]))


def test_output_checksum_keys_are_checked(tmp_path) -> None:
    from rollcan.vehicle import ConfigError

    dbc = maker_dbc(LAYOUTS["honda"], tmp_path)
    cases = {
        # Honda's checksum is 4 bits: an 8-bit CRC does not fit.
        "crc8_sae_j1850": "crc8_sae_j1850 needs an unsigned 8-bit field of whole bytes",
        "nosuch": "must be one of",
    }
    for algorithm, expected in cases.items():
        output = {"dbc": str(dbc), "crc_algorithm": algorithm, "crc_signal": "CHECKSUM",
                  "counter_signal": "COUNTER"}  # fmt: skip
        with pytest.raises(ConfigError, match=expected):
            config_from_dict({"output": output}, "test", base_dir=tmp_path)
    with pytest.raises(
        ConfigError, match=r"lacks signals \['ROLLCAN_STATE_COUNTER', 'ROLLCAN_STATE_CRC'\]"
    ):
        config_from_dict({"output": {"dbc": str(dbc)}}, "test", base_dir=tmp_path)
    output = {"dbc": str(dbc), "crc_algorithm": "honda", "crc_signal": "CHECKSUM",
              "counter_signal": "COUNTER", "data_id": 5}  # fmt: skip
    with pytest.raises(ConfigError, match="honda takes a data ID of kind none"):
        config_from_dict({"output": output}, "test", base_dir=tmp_path)
