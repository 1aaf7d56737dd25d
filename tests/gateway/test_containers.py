"""AUTOSAR container messages (cantools reads them from ARXML) are refused as inputs and
outputs with a ConfigError that says why: a container frame carries a varying set of
PDUs, each behind its own header, so it has no fixed length, layout, checksum or counter.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from rollcan.gateway.config import config_from_dict, load_database
from rollcan.vehicle import ConfigError

ARXML = """<?xml version="1.0" encoding="UTF-8"?>
<AUTOSAR xmlns="http://autosar.org/schema/r4.0" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:schemaLocation="http://autosar.org/schema/r4.0 AUTOSAR_00046.xsd">
  <AR-PACKAGES>
    <AR-PACKAGE>
      <SHORT-NAME>Car</SHORT-NAME>
      <ELEMENTS>
        <CAN-CLUSTER>
          <SHORT-NAME>Chassis</SHORT-NAME>
          <CAN-CLUSTER-VARIANTS>
            <CAN-CLUSTER-CONDITIONAL>
              <BAUDRATE>500000</BAUDRATE>
              <PHYSICAL-CHANNELS>
                <CAN-PHYSICAL-CHANNEL>
                  <SHORT-NAME>Channel</SHORT-NAME>
                  <FRAME-TRIGGERINGS>
                    <CAN-FRAME-TRIGGERING>
                      <SHORT-NAME>ImuContainerTriggering</SHORT-NAME>
                      <FRAME-REF DEST="CAN-FRAME">/Car/IMU_CONTAINER</FRAME-REF>
                      <CAN-ADDRESSING-MODE>STANDARD</CAN-ADDRESSING-MODE>
                      <CAN-FRAME-RX-BEHAVIOR>CAN-FD</CAN-FRAME-RX-BEHAVIOR>
                      <CAN-FRAME-TX-BEHAVIOR>CAN-FD</CAN-FRAME-TX-BEHAVIOR>
                      <IDENTIFIER>1280</IDENTIFIER>
                    </CAN-FRAME-TRIGGERING>
                  </FRAME-TRIGGERINGS>
                  <PDU-TRIGGERINGS>
                    <PDU-TRIGGERING>
                      <SHORT-NAME>YawPduTriggering</SHORT-NAME>
                      <I-PDU-REF DEST="I-SIGNAL-I-PDU">/Car/YAW_PDU</I-PDU-REF>
                    </PDU-TRIGGERING>
                  </PDU-TRIGGERINGS>
                </CAN-PHYSICAL-CHANNEL>
              </PHYSICAL-CHANNELS>
            </CAN-CLUSTER-CONDITIONAL>
          </CAN-CLUSTER-VARIANTS>
        </CAN-CLUSTER>
        <CAN-FRAME>
          <SHORT-NAME>IMU_CONTAINER</SHORT-NAME>
          <FRAME-LENGTH>64</FRAME-LENGTH>
          <PDU-TO-FRAME-MAPPINGS>
            <PDU-TO-FRAME-MAPPING>
              <SHORT-NAME>ImuContainerMapping</SHORT-NAME>
              <PACKING-BYTE-ORDER>MOST-SIGNIFICANT-BYTE-LAST</PACKING-BYTE-ORDER>
              <PDU-REF DEST="CONTAINER-I-PDU">/Car/ImuContainerPdu</PDU-REF>
              <START-POSITION>0</START-POSITION>
            </PDU-TO-FRAME-MAPPING>
          </PDU-TO-FRAME-MAPPINGS>
        </CAN-FRAME>
        <CONTAINER-I-PDU>
          <SHORT-NAME>ImuContainerPdu</SHORT-NAME>
          <LENGTH>64</LENGTH>
          <CONTAINED-PDU-TRIGGERING-REFS>
            <CONTAINED-PDU-TRIGGERING-REF DEST="PDU-TRIGGERING">/Car/Chassis/Channel/YawPduTriggering</CONTAINED-PDU-TRIGGERING-REF>
          </CONTAINED-PDU-TRIGGERING-REFS>
          <HEADER-TYPE>SHORT-HEADER</HEADER-TYPE>
        </CONTAINER-I-PDU>
        <I-SIGNAL-I-PDU>
          <SHORT-NAME>YAW_PDU</SHORT-NAME>
          <LENGTH>8</LENGTH>
          <CONTAINED-I-PDU-PROPS>
            <HEADER-ID-SHORT-HEADER>17</HEADER-ID-SHORT-HEADER>
          </CONTAINED-I-PDU-PROPS>
          <I-SIGNAL-TO-PDU-MAPPINGS>
            <I-SIGNAL-TO-I-PDU-MAPPING>
              <SHORT-NAME>YawRateMapping</SHORT-NAME>
              <I-SIGNAL-REF DEST="I-SIGNAL">/Car/YawRate</I-SIGNAL-REF>
              <PACKING-BYTE-ORDER>MOST-SIGNIFICANT-BYTE-LAST</PACKING-BYTE-ORDER>
              <START-POSITION>0</START-POSITION>
            </I-SIGNAL-TO-I-PDU-MAPPING>
          </I-SIGNAL-TO-PDU-MAPPINGS>
        </I-SIGNAL-I-PDU>
        <I-SIGNAL>
          <SHORT-NAME>YawRate</SHORT-NAME>
          <LENGTH>16</LENGTH>
          <SYSTEM-SIGNAL-REF DEST="SYSTEM-SIGNAL">/Car/YawRateSystemSignal</SYSTEM-SIGNAL-REF>
        </I-SIGNAL>
        <SYSTEM-SIGNAL>
          <SHORT-NAME>YawRateSystemSignal</SHORT-NAME>
        </SYSTEM-SIGNAL>
      </ELEMENTS>
    </AR-PACKAGE>
  </AR-PACKAGES>
</AUTOSAR>
"""  # noqa: E501 (an AUTOSAR file's own reference lines)


@pytest.fixture
def arxml(tmp_path: Path) -> Path:
    path = tmp_path / "car.arxml"
    path.write_text(ARXML)
    return path


def test_cantools_reads_the_container_and_its_frames_vary_in_length(arxml) -> None:
    db = load_database(arxml)
    container = db.get_message_by_name("IMU_CONTAINER")
    assert container.is_container and container.is_fd and container.length == 64
    (pdu,) = container.contained_messages
    assert (pdu.name, pdu.header_id, [s.name for s in pdu.signals]) == ("YAW_PDU", 17, ["YawRate"])
    data = container.encode([(pdu, {"YawRate": 1234})])
    # A short header (3-byte ID, 1-byte length) and the PDU: 12 bytes, not the frame's 64.
    assert len(data) == 12
    assert container.decode(data, decode_containers=True) == [(pdu, {"YawRate": 1234})]


@pytest.mark.parametrize(
    ("message", "expected"),
    [
        ("IMU_CONTAINER", "'IMU_CONTAINER': an AUTOSAR container \\(of YAW_PDU\\)"),
        ("YAW_PDU", "'YAW_PDU': a PDU inside the AUTOSAR container IMU_CONTAINER"),
    ],
)
def test_an_input_from_a_container_is_refused(arxml, message, expected) -> None:
    data = {
        "dbc": str(arxml),
        "inputs": {"yaw_rate": {"message": message, "signal": "YawRate", "period": 0.01}},
    }
    with pytest.raises(ConfigError, match=expected) as raised:
        config_from_dict(data, "car.toml", base_dir=arxml.parent)
    assert "container messages are not supported" in str(raised.value)
    assert str(raised.value).startswith("car.toml: inputs.yaw_rate.message = ")


def test_an_output_container_is_refused(arxml) -> None:
    data = {"output": {"dbc": str(arxml), "state_message": "IMU_CONTAINER"}}
    with pytest.raises(ConfigError, match=r"output\.state_message = 'IMU_CONTAINER': an AUTOSAR"):
        config_from_dict(data, "car.toml", base_dir=arxml.parent)
