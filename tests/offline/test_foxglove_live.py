"""`rollcan run --foxglove`: the live view's server, read by a client on 127.0.0.1.

The client speaks the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1) over a
plain socket: the handshake, the server's advertisement, a subscription and the binary
message frames (op 1, subscription id, log time, payload), so what a Foxglove app would
see is checked byte for byte against estimates.mcap's messages of the same steps.
"""

from __future__ import annotations

import base64
import hashlib
import json
import os
import socket
import struct
import subprocess
import sys
import time

import pytest

from rollcan.offline.estimates_mcap import StepMessages
from rollcan.offline.foxglove_live import FoxgloveLive
from rollcan.offline.replay import ESTIMATE_COLUMNS, state_values, steps

_ACCEPT_GUID = "258EAFA5-E914-47DA-95CA-C5AB0DC85B11"  # RFC 6455
TEXT, BINARY, CLOSE, PING = 0x1, 0x2, 0x8, 0x9


class Client:
    """A WebSocket client of RFC 6455's essentials: unfragmented frames, masked sends."""

    def __init__(self, port: int, subprotocol: str = "foxglove.sdk.v1") -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        self.sock.sendall(
            (
                f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\n"
                f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                f"Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: {subprotocol}\r\n\r\n"
            ).encode()
        )
        head = b""
        while not head.endswith(b"\r\n\r\n"):  # byte by byte: a frame may follow at once
            head += self._exactly(1)
        lines = head.decode().split("\r\n")
        assert lines[0].startswith("HTTP/1.1 101"), lines[0]
        headers = {k.lower(): v for k, _, v in (line.partition(": ") for line in lines[1:])}
        digest = hashlib.sha1((key + _ACCEPT_GUID).encode()).digest()
        assert headers["sec-websocket-accept"] == base64.b64encode(digest).decode()
        assert headers["sec-websocket-protocol"] == subprotocol

    def _exactly(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.sock.recv(n - len(data))
            assert chunk, "the server closed the connection"
            data += chunk
        return data

    def receive(self) -> tuple[int, bytes]:
        """The next data frame: (opcode, payload); pings are answered."""
        while True:
            b0, b1 = self._exactly(2)
            assert b0 & 0x80 and not b1 & 0x80  # whole frames, unmasked from a server
            n = b1 & 0x7F
            if n == 126:
                (n,) = struct.unpack(">H", self._exactly(2))
            elif n == 127:
                (n,) = struct.unpack(">Q", self._exactly(8))
            opcode, payload = b0 & 0x0F, self._exactly(n)
            if opcode == PING:
                self._send(0xA, payload)
                continue
            return opcode, payload

    def send_text(self, text: str) -> None:
        self._send(TEXT, text.encode())

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        size = bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(bytes([0x80 | opcode]) + size + mask + masked)

    def close(self) -> None:
        self.sock.close()


def _advertised(client: Client, topics: int) -> dict[str, dict]:
    """The channels the server advertises, by topic, once `topics` of them are known."""
    channels: dict[str, dict] = {}
    while len(channels) < topics:
        opcode, payload = client.receive()
        if opcode == TEXT:
            message = json.loads(payload)
            if message["op"] == "advertise":
                channels |= {c["topic"]: c for c in message["channels"]}
    return channels


def test_a_viewer_gets_each_step_on_the_channels_of_estimates_mcap(scenario_files) -> None:
    pytest.importorskip("foxglove", reason="the live view needs the foxglove extra")
    results = []
    for result in steps(scenario_files("fishhook").log):
        results.append(result)
        if len(results) == 40:
            break
    expected = StepMessages(ESTIMATE_COLUMNS, state_values)
    view = FoxgloveLive(port=0)
    client = Client(view.port)
    try:
        channels = _advertised(client, len(expected.channels))
        assert set(channels) == {topic for topic, _, _ in expected.channels}
        for topic, title, schema in expected.channels:
            channel = channels[topic]
            assert (channel["encoding"], channel["schemaEncoding"]) == ("json", "jsonschema")
            assert channel["schemaName"] == title
            assert json.loads(channel["schema"]) == json.loads(schema)
        view.publish(results[0])  # nobody subscribed: nothing is sent, nothing fails
        subscriptions = [
            {"id": k, "channelId": channels[topic]["id"]}
            for k, (topic, _, _) in enumerate(expected.channels)
        ]
        client.send_text(json.dumps({"op": "subscribe", "subscriptions": subscriptions}))
        deadline = time.monotonic() + 10
        while not all(c.has_sinks() for c in view._channels):
            assert time.monotonic() < deadline, "the subscription never arrived"
            time.sleep(0.01)
        before = time.time_ns()
        for result in results[1:]:
            view.publish(result)
        received: list[tuple[int, int, bytes]] = []
        while len(received) < 4 * (len(results) - 1):
            opcode, payload = client.receive()
            if opcode == BINARY:
                assert payload[0] == 0x01  # message data
                subscription, log_time = struct.unpack_from("<IQ", payload, 1)
                received.append((subscription, log_time, payload[13:]))
        for k in range(len(expected.channels)):
            on_channel = [data for sub, _, data in received if sub == k]
            assert on_channel == [expected.texts(r)[k].encode() for r in results[1:]]
        assert all(before <= log_time <= time.time_ns() for _, log_time, _ in received)
    finally:
        client.close()
        view.close()


def test_run_without_the_extra_says_which_one_to_install() -> None:
    code = (
        "import sys; sys.modules['foxglove'] = None\n"  # import raises ModuleNotFoundError
        "from rollcan.cli import main\n"
        "sys.exit(main(['run', '--foxglove', '0']))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 2
    assert "pip install 'rollcan[foxglove]'" in done.stderr
