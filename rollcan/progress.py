"""A one-line progress report for the long commands (replay, simulate, calibrate).

On a terminal the line is redrawn in place at most every `interval` seconds: what is done,
the percentage and the time left (ETA) where the total is known. Anywhere else (a pipe, a
file, a journal) it writes nothing, so logs and scripts see only results. `update` is
cheap when it has nothing to draw (one clock read), so callers may call it every step.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import Literal, TextIO

Stream = TextIO | Literal["stderr"] | None
"""Where a command reports progress: a stream, "stderr" (sys.stderr when it starts), or
None for no report."""


def _clock(seconds: float) -> str:
    """A duration as M:SS or H:MM:SS."""
    whole = max(round(seconds), 0)
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


class Progress:
    """`update(fraction, detail)` redraws "label: 42% detail, ETA 0:31"; `done()` ends the
    line. `fraction` is in [0, 1], or None where the total is not known (no % and no ETA).

    A report goes to `stream` only if it is a terminal. `clock`: s, monotonic.
    """

    def __init__(
        self,
        label: str,
        stream: Stream = "stderr",
        interval: float = 0.5,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        out = sys.stderr if stream == "stderr" else stream
        self.stream = out
        self.enabled = out is not None and out.isatty()
        self.label = label
        self.interval = interval
        self._clock = clock
        self.start = self._clock()
        self._next = self.start + interval
        self._drawn = 0  # length of the last line drawn, to blank what is left of it

    def update(self, fraction: float | None, detail: str = "") -> None:
        """Redraw if the interval has passed (and the stream is a terminal)."""
        if not self.enabled:
            return
        now = self._clock()
        if now < self._next:
            return
        self._next = now + self.interval
        self._draw(self.line(fraction, detail, now - self.start))

    def line(self, fraction: float | None, detail: str, elapsed: float) -> str:
        """The report for `fraction` done after `elapsed` s."""
        parts = [f"{self.label}:"]
        if fraction is not None and math.isfinite(fraction):
            fraction = min(max(fraction, 0.0), 1.0)
            parts.append(f"{100.0 * fraction:5.1f}%")
        if detail:
            parts.append(detail)
        text = " ".join(parts)
        if fraction is not None and 0.0 < fraction < 1.0 and elapsed > 0.0:
            text += f", ETA {_clock(elapsed * (1.0 - fraction) / fraction)}"
        return text + f" ({_clock(elapsed)} so far)"

    def _draw(self, text: str) -> None:
        assert self.stream is not None
        pad = " " * max(self._drawn - len(text), 0)
        self.stream.write(f"\r{text}{pad}")
        self.stream.flush()
        self._drawn = len(text)

    def done(self) -> None:
        """End the line (if one was drawn)."""
        if self.enabled and self._drawn:
            assert self.stream is not None
            self.stream.write("\n")
            self.stream.flush()
            self._drawn = 0
