"""estimates.parquet: replay's estimates as a Parquet table, written from column arrays.

The same columns as estimates.csv (rollcan.offline.replay.ESTIMATE_COLUMNS), each value
the float64 the CSV's text stands for (float64 columns, the warning level and faults as
int64, the estimators' names as strings), in row groups of `ROWS` steps. Writing a float
costs no decimal text (a repr per float is a third of a one-hour replay's time outside
the estimator bank; docs/performance.md). Needs pyarrow (the `fleet` extra).
"""

from __future__ import annotations

from pathlib import Path

from rollcan.gateway.step import StepResult

ROWS = 1 << 16
"""Steps per row group (about 11 minutes of log at 100 Hz)."""


class ParquetEstimates:
    """Collects each step's estimates and writes them as row groups of `path`."""

    def __init__(self, path: Path, columns: tuple[str, ...], values) -> None:
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise ValueError(
                "estimates.parquet needs pyarrow: pip install 'rollcan[fleet]'"
            ) from None
        self._pa = pa
        floats = columns[:-4]
        fields = [(name, pa.float64()) for name in floats]
        fields += [
            (columns[-4], pa.int64()),
            (columns[-3], pa.string()),
            (columns[-2], pa.string()),
            (columns[-1], pa.int64()),
        ]
        self.schema = pa.schema(fields)
        self._writer = pq.ParquetWriter(str(path), self.schema)
        self._values = values  # States -> its float fields, in the columns' order
        self._rows: list[tuple] = []

    def write(self, result: StepResult) -> None:
        s = result.states
        self._rows.append(
            (
                result.now,
                *self._values(s),
                int(s.warning_level),
                s.phi_source.name,
                s.vy_source.name,
                int(result.faults),
            )
        )
        if len(self._rows) >= ROWS:
            self._flush()

    def _flush(self) -> None:
        if not self._rows:
            return
        columns = list(zip(*self._rows, strict=True))
        arrays = [
            self._pa.array(col, type=field.type)
            for col, field in zip(columns, self.schema, strict=True)
        ]
        self._writer.write_table(self._pa.Table.from_arrays(arrays, schema=self.schema))
        self._rows = []

    def close(self) -> None:
        self._flush()
        self._writer.close()
