"""rollcan: a CAN gateway that estimates vehicle roll and lateral velocity and warns of rollover.

Estimators after J. Ryu, N. K. Moshchuk, S.-K. Chen, "Vehicle State Estimation for Roll
Control System", Proc. 2007 American Control Conference, pp. 1618-1623.
"""

import os

# The estimators work on 2x2 to 5x5 matrices, where BLAS worker threads only add wake-up
# latency (on a loaded machine many times the arithmetic; docs/performance.md, "Notes").
# This must run before numpy is first imported to take effect.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
