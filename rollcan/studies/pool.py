"""The studies' independent parts (a vehicle, a vehicle on one road) on local processes.

Each part simulates and replays on its own and returns its figures, so the parts of a
study run side by side on the machine's cores and give what they give one after the
other: the plant, the sensors and the replays are deterministic and share nothing but the
files each part writes into its own folder. (A calibration's fit in a worker was seen to
differ from one in this process at about 1e-10 relative; every study figure was the same.)
"""

from __future__ import annotations

import multiprocessing
import os
import pickle
import sys
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def study_workers(workers: int | None, parts: int) -> int:
    """The processes for `parts` parts: `workers`, at most `parts`. The default is up to
    twice the cores: a study's parts are few and alike (three vehicles), and three on two
    cores share them and finish together (1.5 parts' time) where a second round would
    wait for the third alone (2 parts' time)."""
    return max(1, min(workers or 2 * (os.cpu_count() or 1), parts))


def map_parts(fn: Callable[[T], R], parts: Iterable[T], workers: int | None = None) -> list[R]:
    """`[fn(p) for p in parts]`, in order, on up to `workers` processes (default:
    `study_workers`; 1, or no fork on this platform: in this process). `fn` must pickle: a
    module-level function, or a functools.partial of one.

    The workers are forked: they start with what this process has (the simulator's runs
    so far), and a script that calls this is not run again in them, as spawned workers
    would (the reproduce-* scripts have no `__main__` guard)."""
    parts = list(parts)
    n = study_workers(workers, len(parts))
    if n == 1 or "fork" not in multiprocessing.get_all_start_methods():
        return [fn(p) for p in parts]
    with ProcessPoolExecutor(max_workers=n, mp_context=multiprocessing.get_context("fork")) as pool:
        return list(pool.map(fn, parts))


def to_stderr(text: str) -> None:
    """A study's progress line on stderr, at once (the scripts' log; a worker can be
    given it)."""
    print(text, file=sys.stderr, flush=True)


def _silent(_text: str) -> None:
    pass


def portable_log(log: Callable[[str], None]) -> Callable[[str], Any]:
    """`log` if a worker process can be given it (print can), else a silent one: a
    closure's progress lines are not worth failing a study for."""
    try:
        pickle.dumps(log)
    except (pickle.PicklingError, AttributeError, TypeError):
        return _silent
    return log
