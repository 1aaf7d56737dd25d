"""estimates.parquet: replay's estimates as a Parquet table, written from column arrays.

The same columns as estimates.csv (rollcan.offline.replay.ESTIMATE_COLUMNS), each value
the float64 the CSV's text stands for (float64 columns, the warning level, wheel_lift and
faults as int64, the estimators' names as strings), in row groups of `ROWS` steps. A
step's values go into preallocated numpy blocks (no decimal text, no Python object per
value kept); each full block becomes one row group, column by column. Needs pyarrow (the
`fleet` extra).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from rollcan.estimation.signals import Estimator, States
from rollcan.gateway.step import StepResult

ROWS = 1 << 16
"""Steps per row group (about 11 minutes of log at 100 Hz)."""

_NAMES = [Estimator(k).name for k in range(max(map(int, Estimator)) + 1)]
"""Estimator names by value (the estimators' values run 0, 1, 2, ... without a gap)."""


class ParquetEstimates:
    """Collects each step's estimates and writes them as row groups of `path`.

    `columns`: t, the float columns, then warning_level, wheel_lift, phi_source, vy_source,
    faults;
    `values`: States -> its float fields in the columns' order; `rows`: steps per row
    group (`ROWS` if None).
    """

    def __init__(
        self,
        path: Path,
        columns: tuple[str, ...],
        values: Callable[[States], tuple[Any, ...]],
        rows: int | None = None,
    ) -> None:
        try:
            import pyarrow as pa
            import pyarrow.compute as pc
            import pyarrow.parquet as pq
        except ImportError:
            raise ValueError(
                "estimates.parquet needs pyarrow: pip install 'rollcan[fleet]'"
            ) from None
        self._pa, self._pc = pa, pc
        floats = columns[:-5]
        fields = [(name, pa.float64()) for name in floats]
        fields += [
            (columns[-5], pa.int64()),
            (columns[-4], pa.int64()),
            (columns[-3], pa.string()),
            (columns[-2], pa.string()),
            (columns[-1], pa.int64()),
        ]
        self.schema = pa.schema(fields)
        self._writer = pq.ParquetWriter(str(path), self.schema)
        self._values = values
        self._names = pa.array(_NAMES, type=pa.string())
        rows = rows or ROWS
        self._floats = np.empty((rows, len(floats)))
        # level, wheel lift, phi and vy sources, faults
        self._ints = np.empty((rows, 5), dtype=np.int64)
        self._n = 0

    def write(self, result: StepResult) -> None:
        s = result.states
        n = self._n
        self._floats[n] = (result.now, *self._values(s))
        self._ints[n] = (s.warning_level, s.wheel_lift, s.phi_source, s.vy_source, result.faults)
        self._n = n = n + 1
        if n == len(self._floats):
            self._flush()

    def _flush(self) -> None:
        n = self._n
        if not n:
            return
        pa, take = self._pa, self._pc.take
        floats, ints = self._floats[:n], self._ints[:n]
        arrays = [pa.array(floats[:, j]) for j in range(floats.shape[1])]
        arrays += [
            pa.array(ints[:, 0]),
            pa.array(ints[:, 1]),
            take(self._names, pa.array(ints[:, 2])),
            take(self._names, pa.array(ints[:, 3])),
            pa.array(ints[:, 4]),
        ]
        self._writer.write_table(pa.Table.from_arrays(arrays, schema=self.schema))
        self._n = 0

    def close(self) -> None:
        self._flush()
        self._writer.close()
