"""A real virtual bus whose send or receive fail on demand, for the bus-error tests."""

from __future__ import annotations

import threading

import can


class FlakyBus(can.BusABC):
    """Wraps a real bus; while `fail_send` / `fail_recv` is set, send / receive raise
    can.CanOperationError (an interface error, as python-can raises them)."""

    def __init__(
        self,
        inner: can.BusABC,
        fail_send: threading.Event | None = None,
        fail_recv: threading.Event | None = None,
    ) -> None:
        self.inner = inner
        self.fail_send = fail_send or threading.Event()
        self.fail_recv = fail_recv or threading.Event()
        super().__init__(channel=inner.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.fail_send.is_set():
            raise can.CanOperationError("injected send failure")
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.fail_recv.is_set():
            raise can.CanOperationError("injected receive failure")
        return self.inner.recv(timeout), True  # the inner bus filtered it already

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()
