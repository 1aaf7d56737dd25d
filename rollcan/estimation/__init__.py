"""The paper's estimators (Ryu, Moshchuk and Chen, ACC 2007). Pure numpy; knows no CAN.

from rollcan.estimation import EstimatorBank, Inputs, Input
bank = EstimatorBank(default_vehicle)
states = bank.step(Inputs(ay_m=2.0, valid=Input.LAT_ACCEL), dt=0.01)
"""

from rollcan.estimation.bank import EstimatorBank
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
