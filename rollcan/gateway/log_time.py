"""The replay time rule: recorded timestamps -> arrival times the step clock can follow.

A log's clock can go back, jump ahead, repeat, or mix an absolute (epoch) stamp into
relative time. The rule, with the loop period P and the gap limit G (`gap_limit`):

- Frames are used in the order they are in the file (arrival order), each at its own
  stamp; replay time is the log's time, plus an offset once the log's clock went back.
- A stamp equal to the previous one, or behind it by at most P: the frame is used at the
  previous frame's time (counted as `reordered`; P is the step resolution anyway).
- Behind by more than P (up to G): the log's clock was set back. Its frames are used in
  arrival order from the previous frame's time on; replay time runs ahead of log time by
  the sum of such steps (`clock_back`, listed).
- Ahead or behind by more than G: the frame is held until the next one tells. If the next
  frame continues the old timeline (within G of it), the held frame's stamp was an
  outlier (one epoch stamp among relative ones, one line stamped +600 s): it is used at
  the previous frame's time (`outlier`, listed). Otherwise the log's time really moved:
  ahead, it is a gap: the estimators restart at the new time and nothing is stepped
  through it (`gap`, listed); behind, the clock was set back, as above. A jump before
  anything was stepped restarts the clock at the new frame (`start`, listed).
- A stamp that is not a finite number: the frame is used at the previous frame's time
  (`not_finite`, listed).

So replay time never goes back and never jumps more than G between two frames: no input
makes a replay step longer than its frames span (at most G / P steps a frame).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np

GAP_FLOOR = 1.0
"""s: the least gap limit (100 steps at 100 Hz)."""
MAX_LISTED = 10_000
"""Anomalies listed one by one; beyond that they are counted by kind only."""

ANCHOR, SAME, RESTART = 0, 1, 2
"""What an arrival means for the step clock: the first one, an ordinary one, a restart."""


def gap_limit(timeouts: Iterable[float]) -> float:
    """G: GAP_FLOOR, or the longest input timeout if longer (every input stale by then)."""
    return max([GAP_FLOOR, *timeouts])


@dataclass
class TimeReport:
    """What the rule did to a log's clock; `as_dict()` goes into summary.json."""

    period: float
    gap: float
    reordered: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    anomalies: list[dict[str, Any]] = field(default_factory=list)
    offset: float = 0.0
    """s, replay time minus log time at the end (the sum of the clock's steps back)."""

    def note(
        self, kind: str, t: float, stamp: float, jump: float, frame: int, where: str, action: str
    ) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        if len(self.anomalies) < MAX_LISTED:
            self.anomalies.append(
                {
                    "kind": kind,
                    "t": t,
                    "stamp": stamp if math.isfinite(stamp) else str(stamp),
                    "jump": jump if math.isfinite(jump) else str(jump),
                    "frame": frame,
                    "position": where,
                    "action": action,
                }
            )

    @property
    def restarts(self) -> int:
        """Times the estimators restarted (gaps, and jumps before the first step)."""
        return self.counts.get("gap", 0) + self.counts.get("start", 0)

    def as_dict(self) -> dict[str, Any]:
        return {
            "rule": "docs/replay.md",
            "period": self.period,
            "gap_limit": self.gap,
            "reordered": self.reordered,
            "by_kind": dict(sorted(self.counts.items())),
            "restarts": self.restarts,
            "replay_minus_log_time": self.offset,
            "anomalies": self.anomalies,
            "anomalies_not_listed": sum(self.counts.values()) - len(self.anomalies),
        }


class LogClock:
    """Applies the rule to a stream of recorded frames (see the module docstring).

    `position()` (optional) says where in the file the frame just read is ("line 12").
    `arrivals` runs it over an iterable of frames; `push` and `end` feed it one frame at a
    time (the columnar replay), and `ordinary` takes a run of frames at once where the
    rule has nothing to do but order them: the same rule, one state.
    """

    def __init__(
        self, period: float, gap: float, position: Callable[[], str] | None = None
    ) -> None:
        self.report = TimeReport(period, gap)
        self._position = position or (lambda: "")
        self.last = math.nan
        """Arrival time of the previous frame, s (NaN before the first finite stamp)."""
        self._anchor = math.nan  # the clock's start
        self._early: list[tuple[Any, float, int, str]] = []  # non-finite stamps before any time
        self._held: tuple[Any, float, float, int, str] | None = None
        self.index = 0
        """Frames taken so far."""

    def arrivals(self, frames: Iterable[can.Message]) -> Iterator[tuple[can.Message, float, int]]:
        """(frame, arrival time s, ANCHOR/SAME/RESTART) for every frame, in file order."""
        push, where = self.push, self._position
        for msg in frames:
            yield from push(msg, msg.timestamp, where)
        yield from self.end()

    def ordinary(self, stamps: np.ndarray) -> tuple[int, np.ndarray]:
        """(n, arrivals): how many leading `stamps` (s) the rule only orders, and their
        arrival times, s, taken as `push` would. 0 when the state needs `push` (a frame
        held, or no time yet)."""
        if self._held is not None or math.isnan(self.last) or not len(stamps):
            return 0, stamps[:0]
        report = self.report
        t = stamps + report.offset
        running = np.maximum.accumulate(np.concatenate(([self.last], t)))
        jump = t - running[:-1]
        bad = ~((jump >= -report.period) & (jump <= report.gap))  # NaN is bad too
        n = int(np.argmax(bad)) if bad.any() else len(t)
        arrivals = running[1 : n + 1]
        if n:
            report.reordered += int(np.count_nonzero(jump[:n] < 0))
            self.index += n
            self.last = float(arrivals[-1])
        return n, arrivals

    def push(
        self, msg: Any, stamp: float, where: Callable[[], str]
    ) -> list[tuple[Any, float, int]] | tuple[tuple[Any, float, int], ...]:
        """The (frame, arrival s, kind) this frame releases (none while it is held)."""
        # The usual frame first: on time or later by up to G, nothing held (a NaN fails).
        t = stamp + self.report.offset
        if self._held is None and 0.0 <= t - self.last <= self.report.gap:
            self.index += 1
            self.last = t
            return ((msg, t, SAME),)
        return self._push(msg, stamp, where)

    def _push(
        self, msg: Any, stamp: float, where: Callable[[], str]
    ) -> list[tuple[Any, float, int]] | tuple[tuple[Any, float, int], ...]:
        report, period, gap = self.report, self.report.period, self.report.gap
        self.index += 1
        index = self.index
        last = self.last
        t = stamp + report.offset
        out: list[tuple[Any, float, int]] = []
        if self._held is not None:
            h_msg, h_stamp, h_t, h_index, h_where = self._held
            self._held = None
            if math.isfinite(t) and abs(t - last) <= gap:
                report.note(
                    "outlier",
                    last,
                    h_stamp,
                    h_t - last,
                    h_index,
                    h_where,
                    "used at the previous frame's time",
                )
                out.append((h_msg, last, SAME))
            else:
                last, kind = self._moved(h_stamp, h_t, last, h_index, h_where)
                if kind == RESTART:
                    self._anchor = last
                out.append((h_msg, last, kind))
                t = stamp + report.offset
        if math.isnan(last):  # no time yet
            if not math.isfinite(t):
                self._early.append((msg, stamp, index, where()))
                self.last = last
                return out
            self._anchor = last = t
            out.append((msg, t, ANCHOR))
            for e_msg, e_stamp, e_index, e_where in self._early:
                report.note(
                    "not_finite",
                    t,
                    e_stamp,
                    math.nan,
                    e_index,
                    e_where,
                    "used at the first frame's time",
                )
                out.append((e_msg, t, SAME))
            self._early.clear()
            self.last = last
            return out
        if not math.isfinite(t):
            report.note(
                "not_finite",
                last,
                stamp,
                math.nan,
                index,
                where(),
                "used at the previous frame's time",
            )
            out.append((msg, last, SAME))
            self.last = last
            return out
        jump = t - last
        if abs(jump) > gap:
            if last == self._anchor:  # nothing stepped yet: start the clock here instead
                report.note(
                    "start",
                    t,
                    stamp,
                    jump,
                    index,
                    where(),
                    "the step clock starts here; the frames before it are dropped",
                )
                self._anchor = self.last = t
                out.append((msg, t, RESTART))
            else:
                self._held = (msg, stamp, t, index, where())
                self.last = last
            return out
        if jump < 0:
            if -jump <= period:
                report.reordered += 1
            else:
                report.offset -= jump
                report.note(
                    "clock_back",
                    last,
                    stamp,
                    jump,
                    index,
                    where(),
                    f"frames used in arrival order; replay time = log time "
                    f"+ {report.offset:.6g} s from here",
                )
            t = last
        self.last = t
        if out:
            out.append((msg, t, SAME))
            return out
        return ((msg, t, SAME),)

    def end(self) -> list[tuple[Any, float, int]]:
        """What the end of the log releases: a held frame, or frames that had no time."""
        report = self.report
        out: list[tuple[Any, float, int]] = []
        if self._held is not None:  # the log ends on a jump: nothing after it to tell
            h_msg, h_stamp, h_t, h_index, h_where = self._held
            self._held = None
            self.last, kind = self._moved(h_stamp, h_t, self.last, h_index, h_where)
            out.append((h_msg, self.last, kind))
        early, self._early = self._early, []
        for e_msg, e_stamp, e_index, e_where in early:  # no frame had a finite stamp
            report.note("not_finite", 0.0, e_stamp, math.nan, e_index, e_where, "used at time 0")
            out.append((e_msg, 0.0, ANCHOR if e_index == early[0][2] else SAME))
        return out

    def _moved(
        self, stamp: float, t: float, last: float, index: int, where: str
    ) -> tuple[float, int]:
        """A held frame whose successor did not return: a gap ahead, or the clock set back."""
        report = self.report
        if t > last:
            report.note(
                "gap",
                t,
                stamp,
                t - last,
                index,
                where,
                "estimators restarted; the gap is not stepped",
            )
            return t, RESTART
        report.offset += last - t
        report.note(
            "clock_back",
            last,
            stamp,
            t - last,
            index,
            where,
            f"frames used in arrival order; replay time = log time + {report.offset:.6g} s "
            "from here",
        )
        return last, SAME
