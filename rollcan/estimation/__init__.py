"""The paper's estimators (Ryu, Moshchuk and Chen, ACC 2007). Pure numpy; knows no CAN.

from rollcan.estimation import EstimatorBank, Inputs, Input
bank = EstimatorBank(default_vehicle)
states = bank.step(Inputs(ay_m=2.0, valid=Input.LAT_ACCEL), dt=0.01)
"""

from typing import TYPE_CHECKING

from rollcan.estimation.config import EstimatorConfig, estimator_config_from_dict
from rollcan.estimation.signals import (
    ALL_INPUTS,
    Estimator,
    Input,
    Inputs,
    States,
    WarningLevel,
)

__all__ = [
    "ALL_INPUTS",
    "Estimator",
    "EstimatorBank",
    "EstimatorConfig",
    "Input",
    "Inputs",
    "States",
    "WarningLevel",
    "estimator_config_from_dict",
]

if TYPE_CHECKING:
    from rollcan.estimation.bank import EstimatorBank


def __getattr__(name: str) -> object:
    # The bank pulls in scipy (some 0.3 s): `rollcan status` and the other tools that
    # need only the signal types do not pay for it.
    if name == "EstimatorBank":
        from rollcan.estimation.bank import EstimatorBank

        return EstimatorBank
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
