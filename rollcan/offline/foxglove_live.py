"""A live view of the daemon in Foxglove: `rollcan run --foxglove [PORT]`.

The foxglove-sdk WebSocket server, on this host only (127.0.0.1), publishes each step on
the channels of estimates.mcap (rollcan.offline.estimates_mcap.StepMessages: the same
topics, JSON Schemas and messages), stamped with the wall clock as it is sent (the
messages' `t` is the step's own time, on the daemon's monotonic clock).
In Foxglove: "Open connection", Foxglove WebSocket, ws://127.0.0.1:PORT; from another
machine through an SSH tunnel (`ssh -L PORT:127.0.0.1:PORT pi`), never open to the
vehicle's network. A step with no viewer subscribed costs one check a channel. Needs
foxglove-sdk (the `foxglove` extra: binary wheels for Linux x86_64 and aarch64).
"""

from __future__ import annotations

import logging
import time
from typing import Any

from rollcan.gateway.step import StepResult
from rollcan.offline.estimates_mcap import StepMessages
from rollcan.offline.replay import ESTIMATE_COLUMNS, state_values

log = logging.getLogger(__name__)

DEFAULT_PORT = 8765
"""Foxglove's own default port for a WebSocket data source."""
EXTRA = "pip install 'rollcan[foxglove]'"


def needs_foxglove() -> Any:
    """The foxglove package (foxglove-sdk), or ValueError naming the extra."""
    try:
        import foxglove
    except ImportError:
        raise ValueError(f"--foxglove needs the foxglove-sdk package: {EXTRA}") from None
    return foxglove


class FoxgloveLive:
    """The WebSocket server and its four channels; `publish` is the daemon's per-step hook.

    `port` 0 takes a free one (`self.port` says which).
    """

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1") -> None:
        foxglove = needs_foxglove()
        self._messages = StepMessages(ESTIMATE_COLUMNS, state_values)
        self._context = foxglove.Context()  # rollcan's channels only, not the process's
        self._channels = [
            foxglove.Channel(
                topic,
                schema=foxglove.Schema(name=title, encoding="jsonschema", data=schema),
                message_encoding="json",
                context=self._context,
            )
            for topic, title, schema in self._messages.channels
        ]
        self.server = foxglove.start_server(
            name="rollcan", host=host, port=port, context=self._context
        )
        self.port: int = self.server.port
        log.info("Foxglove live view on ws://%s:%d", host, self.port)

    def publish(self, result: StepResult) -> None:
        """Send the step's messages to the viewers subscribed to them."""
        channels = self._channels
        if not any(channel.has_sinks() for channel in channels):
            return
        ns = time.time_ns()
        for channel, text in zip(channels, self._messages.texts(result), strict=True):
            if channel.has_sinks():
                channel.log(text.encode(), log_time=ns)

    def close(self) -> None:
        """Stop the server (the viewers see it go)."""
        self.server.stop()
