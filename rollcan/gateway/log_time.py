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
    """

    def __init__(
        self, period: float, gap: float, position: Callable[[], str] | None = None
    ) -> None:
        self.report = TimeReport(period, gap)
        self._position = position or (lambda: "")

    def arrivals(self, frames: Iterable[can.Message]) -> Iterator[tuple[can.Message, float, int]]:
        """(frame, arrival time s, ANCHOR/SAME/RESTART) for every frame, in file order."""
        report, period, gap = self.report, self.report.period, self.report.gap
        last = anchor = math.nan  # arrival of the previous frame; the clock's start
        early: list[tuple[can.Message, int, str]] = []  # non-finite stamps before any time
        held: tuple[can.Message, float, int, str] | None = None
        index = 0
        for msg in frames:
            index += 1
            t = msg.timestamp + report.offset
            if held is not None:
                h_msg, h_t, h_index, h_where = held
                held = None
                if math.isfinite(t) and abs(t - last) <= gap:
                    report.note(
                        "outlier",
                        last,
                        h_msg.timestamp,
                        h_t - last,
                        h_index,
                        h_where,
                        "used at the previous frame's time",
                    )
                    yield h_msg, last, SAME
                else:
                    last, kind = self._moved(h_msg, h_t, last, h_index, h_where)
                    if kind == RESTART:
                        anchor = last
                    yield h_msg, last, kind
                    t = msg.timestamp + report.offset
            if math.isnan(last):  # no time yet
                if not math.isfinite(t):
                    early.append((msg, index, self._position()))
                    continue
                anchor = last = t
                yield msg, t, ANCHOR
                for e_msg, e_index, e_where in early:
                    report.note(
                        "not_finite",
                        t,
                        e_msg.timestamp,
                        math.nan,
                        e_index,
                        e_where,
                        "used at the first frame's time",
                    )
                    yield e_msg, t, SAME
                early.clear()
                continue
            if not math.isfinite(t):
                report.note(
                    "not_finite",
                    last,
                    msg.timestamp,
                    math.nan,
                    index,
                    self._position(),
                    "used at the previous frame's time",
                )
                yield msg, last, SAME
                continue
            jump = t - last
            if abs(jump) > gap:
                if last == anchor:  # nothing stepped yet: start the clock here instead
                    report.note(
                        "start",
                        t,
                        msg.timestamp,
                        jump,
                        index,
                        self._position(),
                        "the step clock starts here; the frames before it are dropped",
                    )
                    anchor = last = t
                    yield msg, t, RESTART
                else:
                    held = (msg, t, index, self._position())
                continue
            if jump < 0:
                if -jump <= period:
                    report.reordered += 1
                else:
                    report.offset -= jump
                    report.note(
                        "clock_back",
                        last,
                        msg.timestamp,
                        jump,
                        index,
                        self._position(),
                        f"frames used in arrival order; replay time = log time "
                        f"+ {report.offset:.6g} s from here",
                    )
                t = last
            last = t
            yield msg, t, SAME
        if held is not None:  # the log ends on a jump: nothing after it to tell
            h_msg, h_t, h_index, h_where = held
            last, kind = self._moved(h_msg, h_t, last, h_index, h_where)
            yield h_msg, last, kind
        for e_msg, e_index, e_where in early:  # no frame had a finite stamp
            report.note(
                "not_finite",
                0.0,
                e_msg.timestamp,
                math.nan,
                e_index,
                e_where,
                "used at time 0",
            )
            yield e_msg, 0.0, ANCHOR if e_index == early[0][1] else SAME

    def _moved(
        self, msg: can.Message, t: float, last: float, index: int, where: str
    ) -> tuple[float, int]:
        """A held frame whose successor did not return: a gap ahead, or the clock set back."""
        report = self.report
        if t > last:
            report.note(
                "gap",
                t,
                msg.timestamp,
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
            msg.timestamp,
            t - last,
            index,
            where,
            f"frames used in arrival order; replay time = log time + {report.offset:.6g} s "
            "from here",
        )
        return last, SAME
