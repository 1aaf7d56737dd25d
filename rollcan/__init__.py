"""rollcan: a CAN gateway that estimates vehicle roll and lateral velocity and warns of rollover.

Estimators after J. Ryu, N. K. Moshchuk, S.-K. Chen, "Vehicle State Estimation for Roll
Control System", Proc. 2007 American Control Conference, pp. 1618-1623.
"""

__version__ = "0.1.0"
