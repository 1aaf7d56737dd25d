"""The output encoder without cantools' strict re-check writes the same bytes as with it."""

from __future__ import annotations

import math
import random

from rollcan.estimation.signals import ALL_INPUTS, Estimator, Input, States, WarningLevel
from rollcan.gateway.config import load_config, load_database
from rollcan.gateway.counts import Counts
from rollcan.gateway.encoder import OutputEncoder


class StrictEncoder(OutputEncoder):
    strict = True


EXTREMES = [0.0, -0.0, 1e-9, -1e9, 1e9, math.inf, -math.inf, math.nan]


def _states(rng: random.Random) -> States:
    def value(scale: float) -> float:
        return rng.choice(EXTREMES) if rng.random() < 0.1 else rng.uniform(-2, 2) * scale

    return States(
        phi=value(0.7),
        p=value(3.0),
        vy=value(10.0),
        vx=value(100.0),
        phi_valid=rng.random() < 0.8,
        p_valid=rng.random() < 0.8,
        vy_valid=rng.random() < 0.8,
        vx_valid=rng.random() < 0.8,
        time_to_rollover=rng.choice([math.inf, rng.uniform(0, 10), -1.0, math.nan]),
        rollover_index=value(2.0),
        warning_level=rng.choice(list(WarningLevel)),
        phi_source=rng.choice([e for e in Estimator if e <= 7]),
        vy_source=rng.choice([e for e in Estimator if e <= 7]),
        low_speed=rng.random() < 0.5,
    )


def test_non_strict_encoding_gives_the_strict_bytes_and_counts():
    config = load_config(None)
    db = load_database(config.output.dbc)
    fast_counts, strict_counts = Counts(), Counts()
    fast = OutputEncoder(db, config.output, fast_counts)
    strict = StrictEncoder(db, config.output, strict_counts)
    assert fast.strict is False
    rng = random.Random(4)
    for k in range(3000):
        states = _states(rng)
        faults = Input(rng.randrange(int(ALL_INPUTS) + 1))
        bus_fault = rng.random() < 0.1
        a = fast.encode(states, faults, bus_fault, k * 0.01)
        b = strict.encode(states, faults, bus_fault, k * 0.01)
        assert [(m.arbitration_id, bytes(m.data), m.timestamp) for m in a] == [
            (m.arbitration_id, bytes(m.data), m.timestamp) for m in b
        ]
    assert fast_counts == strict_counts
    assert sum(fast_counts.clipped.values()) > 0 and sum(fast_counts.not_finite_out.values()) > 0
