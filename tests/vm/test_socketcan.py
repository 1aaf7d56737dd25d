"""Phase 1: python-can's SocketCAN interface against the kernel and can-utils on vcan0.

No rollcan code here: these prove the test bench (VM, vcan, can-utils, python-can) and
record how python-can behaves when the link goes away, which the daemon must handle.
"""

from __future__ import annotations

import errno
import select
import socket
import struct
import time
from pathlib import Path

import can
import cantools
import pytest

from tests.vm.canbus import Candump, cansend, ip_link, link_is_up, open_bus

DBC = Path(__file__).resolve().parents[2] / "dbc" / "rollcan.dbc"


def _input_ids() -> list[int]:
    """The IDs of the messages the vehicle sends to rollcan in the project's DBC."""
    db = cantools.database.load_file(DBC)
    ids = sorted(msg.frame_id for msg in db.messages if "VEHICLE" in msg.senders)
    assert ids, "the DBC has no VEHICLE messages"
    return ids


def _recv_all(bus: can.BusABC, quiet: float = 1.0) -> list[can.Message]:
    """Every frame `bus` receives until it has been quiet for `quiet` seconds."""
    frames = []
    while (msg := bus.recv(timeout=quiet)) is not None:
        frames.append(msg)
    return frames


def _os_errno(exc: BaseException) -> int | None:
    """The errno of the OSError python-can wrapped into `exc`."""
    cause = exc.__cause__
    return cause.errno if isinstance(cause, OSError) else None


def test_python_can_frame_is_recorded_by_candump(artefacts: Path) -> None:
    sent = can.Message(arbitration_id=0x1A0, data=bytes(range(8)), is_extended_id=False)
    with Candump(artefacts / "candump.log") as dump, open_bus() as bus:
        bus.send(sent)
        time.sleep(0.5)
        dump.stop()
        frames = dump.frames()
    assert [(f.arbitration_id, f.is_extended_id, bytes(f.data)) for f in frames] == [
        (0x1A0, False, bytes(range(8)))
    ]
    assert frames[0].channel == "vcan0"


def test_cansend_frame_is_received_by_python_can() -> None:
    with open_bus() as bus:
        cansend("0C2#DEADBEEF")
        cansend("1ABCDEF0#01")
        first = bus.recv(timeout=10)
        second = bus.recv(timeout=10)
    assert first is not None and second is not None
    assert (first.arbitration_id, first.is_extended_id, bytes(first.data)) == (
        0x0C2,
        False,
        bytes.fromhex("DEADBEEF"),
    )
    assert first.dlc == 4
    assert (second.arbitration_id, second.is_extended_id) == (0x1ABCDEF0, True)
    # Finding: every frame on vcan comes from this host, so the kernel flags it
    # MSG_DONTROUTE and python-can reports is_rx=False even for another program's frame.
    # The daemon must not drop frames by is_rx.
    assert first.is_rx is False


def test_kernel_filters_pass_only_the_mapped_ids() -> None:
    mapped = _input_ids()
    filters = [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in mapped]
    unrelated = ["100#00", "3A0#00", "0C3#00", "7FE#00", "1A1#00", "000000C2#00", "1FFFFFFF#00"]
    with open_bus(can_filters=filters) as bus:
        # python-can leaves the filtering to the kernel: the socket holds the filters
        # (struct can_filter: can_id and can_mask, 4 bytes each).
        raw = bus.socket
        installed = raw.getsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, 8 * 64)
        assert len(installed) == 8 * len(filters)
        for frame in unrelated:
            cansend(frame)
        for can_id in mapped:
            cansend(f"{can_id:03X}#11")
        for frame in unrelated:
            cansend(frame)
        # Read the raw socket: anything python-can filtered itself would show up here.
        got = []
        while select.select([raw], [], [], 1.0)[0]:
            can_id, _dlc = struct.unpack("=IB", raw.recv(16)[:5])
            got.append(can_id)
    assert got == mapped


def test_filter_without_extended_key_also_passes_29_bit_frames() -> None:
    """Finding: a filter without "extended" matches a 29-bit ID with the same low bits."""
    with open_bus(can_filters=[{"can_id": 0x0C2, "can_mask": 0x7FF}]) as bus:
        cansend("000000C2#01")
        cansend("1F0000C2#02")
        got = _recv_all(bus)
    assert [(f.arbitration_id, f.is_extended_id) for f in got] == [
        (0x0C2, True),
        (0x1F0000C2, True),
    ]


def test_filter_without_rtr_flag_also_passes_remote_frames() -> None:
    """Finding: a data-frame filter (mask without CAN_RTR_FLAG) passes remote frames too."""
    with open_bus(can_filters=[{"can_id": 0x0C2, "can_mask": 0x7FF, "extended": False}]) as bus:
        cansend("0C2#R")
        cansend("0C2#01")
        got = _recv_all(bus)
    assert [(f.arbitration_id, f.is_remote_frame) for f in got] == [(0x0C2, True), (0x0C2, False)]


def test_link_down_raises_once_on_recv_and_recovers_on_the_same_bus() -> None:
    msg = can.Message(arbitration_id=0x3A0, data=b"\x01", is_extended_id=False)
    with open_bus() as bus:
        bus.send(msg)
        ip_link("set", "vcan0", "down")
        assert not link_is_up()
        # The kernel reports ENETDOWN once to each bound socket ...
        with pytest.raises(can.CanOperationError) as raised:
            bus.recv(timeout=1)
        assert _os_errno(raised.value) == errno.ENETDOWN
        # ... then recv just times out while the link is down.
        assert bus.recv(timeout=0.3) is None
        # Every send while down fails with ENETDOWN (no queueing, no blocking).
        for _ in range(3):
            with pytest.raises(can.CanOperationError) as raised:
                bus.send(msg, timeout=0.2)
            assert _os_errno(raised.value) == errno.ENETDOWN
        ip_link("set", "vcan0", "up")
        # Back up: the same Bus sends and receives, no reopen needed.
        bus.send(msg)
        cansend("0C2#AA")
        got = bus.recv(timeout=5)
    assert got is not None and (got.arbitration_id, bytes(got.data)) == (0x0C2, b"\xaa")


def test_a_short_outage_is_reported_by_the_next_recv_after_the_link_is_back() -> None:
    with open_bus() as bus:
        ip_link("set", "vcan0", "down")
        ip_link("set", "vcan0", "up")
        assert link_is_up()
        with pytest.raises(can.CanOperationError) as raised:
            bus.recv(timeout=1)
        assert _os_errno(raised.value) == errno.ENETDOWN
        cansend("0C2#BB")
        got = bus.recv(timeout=5)
    assert got is not None and bytes(got.data) == b"\xbb"


class _Collector(can.Listener):
    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)


class _CollectorWithOnError(_Collector):
    def __init__(self) -> None:
        super().__init__()
        self.errors: list[Exception] = []

    def on_error(self, exc: Exception) -> None:
        self.errors.append(exc)


def _bounce_under_notifier(listener: _Collector) -> can.Notifier:
    with open_bus() as bus:
        notifier = can.Notifier(bus, [listener], timeout=0.1)
        try:
            ip_link("set", "vcan0", "down")
            time.sleep(1.0)
            ip_link("set", "vcan0", "up")
            time.sleep(0.5)
            cansend("0C2#CC")
            time.sleep(1.5)
        finally:
            notifier.stop()
    return notifier


@pytest.mark.filterwarnings("ignore::pytest.PytestUnhandledThreadExceptionWarning")
def test_notifier_thread_dies_on_link_down_without_on_error() -> None:
    """Finding: a Notifier whose listeners lack on_error stops receiving for good."""
    listener = _Collector()
    notifier = _bounce_under_notifier(listener)
    assert isinstance(notifier.exception, can.CanOperationError)
    assert listener.frames == []


def test_notifier_survives_link_down_with_on_error() -> None:
    listener = _CollectorWithOnError()
    _bounce_under_notifier(listener)
    assert [_os_errno(e) for e in listener.errors] == [errno.ENETDOWN]
    assert [bytes(f.data) for f in listener.frames] == [b"\xcc"]


def test_deleted_interface_needs_a_new_bus() -> None:
    """Finding: a bus bound to a deleted interface never receives from its successor."""
    with open_bus() as old:
        ip_link("delete", "vcan0")
        ip_link("add", "dev", "vcan0", "type", "vcan")
        ip_link("set", "vcan0", "up")
        with pytest.raises(can.CanOperationError) as raised:
            old.recv(timeout=1)
        assert _os_errno(raised.value) == errno.ENODEV
        with pytest.raises(can.CanOperationError):
            old.send(can.Message(arbitration_id=0x3A0, data=b"", is_extended_id=False))
        with open_bus() as new:
            cansend("0C2#DD")
            assert old.recv(timeout=1) is None
            got = new.recv(timeout=5)
    assert got is not None and bytes(got.data) == b"\xdd"
