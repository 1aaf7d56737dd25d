"""The studies' parts on worker processes: the same results, in order, as one by one."""

from __future__ import annotations

import functools
import os

from rollcan.studies.pool import map_parts, portable_log, study_workers, to_stderr


def _pid_and_square(x: int, offset: int) -> tuple[int, int]:
    return os.getpid(), x * x + offset


def test_parts_come_back_in_order_from_other_processes() -> None:
    part = functools.partial(_pid_and_square, offset=1)
    results = map_parts(part, range(6), workers=2)
    assert [value for _pid, value in results] == [x * x + 1 for x in range(6)]
    assert os.getpid() not in {pid for pid, _value in results}


def test_one_worker_runs_the_parts_here() -> None:
    results = map_parts(functools.partial(_pid_and_square, offset=0), [3], workers=4)
    assert results == [(os.getpid(), 9)]
    assert study_workers(None, 1) == 1 and study_workers(8, 3) == 3 and study_workers(1, 5) == 1
    cores = os.cpu_count() or 1
    assert study_workers(None, 3) == min(3, 2 * cores)  # three parts at once on two cores
    assert study_workers(None, 100) == 2 * cores


def test_a_log_a_worker_cannot_be_given_is_left_out() -> None:
    lines: list[str] = []
    assert portable_log(to_stderr) is to_stderr and portable_log(print) is print
    silent = portable_log(lambda text: lines.append(text))
    silent("not kept")
    assert lines == []
