"""The gateway's view of a bank that learns the car: found by protocol, its roll model
summarised in one place for summary.json and the daemon's log."""

from __future__ import annotations

import math
import re

from rollcan.estimation import EstimatorBank, EstimatorConfig
from rollcan.estimation.signals import Inputs, States
from rollcan.gateway.step import adaptive
from rollcan.offline.replay import roll_model_dict
from rollcan.resources import package_data
from rollcan.vehicle import G, load_vehicle


class _Plain:
    """A bank that learns nothing (as a test's stand-in would be)."""

    def step(self, inputs: Inputs, dt: float) -> States:
        return States()

    def reset(self) -> None:
        pass


def _bank() -> EstimatorBank:
    vehicle = load_vehicle(package_data() / "vehicles" / "vw-vanagon.toml")
    return EstimatorBank(vehicle, EstimatorConfig())


def test_an_estimator_bank_is_adaptive_and_a_plain_bank_is_not() -> None:
    bank = _bank()
    assert adaptive(bank) is bank
    assert adaptive(_Plain()) is None
    assert adaptive(None) is None
    assert roll_model_dict(_Plain()) == {}


def test_the_log_line_and_the_summary_give_the_same_roll_model() -> None:
    choice = _bank().roll_choice
    summary = choice.summary()
    line = choice.describe()
    assert line.startswith("the vehicle file's") and summary["adapted"] == []
    k_deg_per_g = float(re.search(r"K ([0-9.]+) deg/g", line).group(1))
    assert math.isclose(k_deg_per_g, math.degrees(summary["K"]) * G, abs_tol=0.006)
    hz = float(re.search(r"w_n ([0-9.]+) Hz", line).group(1))
    assert math.isclose(hz, summary["w_n"] / (2 * math.pi), abs_tol=0.006)
