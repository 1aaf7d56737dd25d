"""A systemd notify socket for the daemon's tests: the datagrams it got, in order."""

from __future__ import annotations

import socket
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def notify_socket(folder: Path) -> Iterator[tuple[str, list[str]]]:
    """(NOTIFY_SOCKET's path, the messages read so far). Read as they come, like systemd,
    until the block has ended and nothing more comes for 0.2 s."""
    path = str(folder / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.2)
    messages: list[str] = []
    stopped = threading.Event()

    def drain() -> None:
        while True:
            try:
                messages.append(sock.recv(4096).decode())
            except TimeoutError:
                if stopped.is_set():
                    return

    reader = threading.Thread(target=drain)
    reader.start()
    try:
        yield path, messages
    finally:
        stopped.set()
        reader.join(2.0)
        sock.close()
