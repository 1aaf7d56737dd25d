"""estimates.csv's columns: one list, each float column a States attribute."""

from __future__ import annotations

import dataclasses

from rollcan.estimation.signals import States
from rollcan.gateway.config import default_config
from rollcan.gateway.step import Gateway
from rollcan.offline.replay import ESTIMATE_COLUMNS, estimate_line


def test_every_float_column_is_a_states_float_and_a_line_has_every_column() -> None:
    fields = {f.name for f in dataclasses.fields(States)}
    assert ESTIMATE_COLUMNS[0] == "t"
    tail = ("warning_level", "wheel_lift", "phi_source", "vy_source", "faults")
    assert ESTIMATE_COLUMNS[-5:] == tail
    for column in ESTIMATE_COLUMNS[1:-5]:
        assert column.lower() in fields, column
        assert isinstance(getattr(States(), column.lower()), float), column
    assert len(set(ESTIMATE_COLUMNS)) == len(ESTIMATE_COLUMNS)
    result = Gateway(default_config()).step(0.0, 0.01)
    assert len(estimate_line(result).rstrip("\r\n").split(",")) == len(ESTIMATE_COLUMNS)
