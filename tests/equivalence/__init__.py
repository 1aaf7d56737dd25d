"""Fast paths against their references: each test runs an optimised part of rollcan and the
library or plain code it stands in for (filterpy, cantools, crccheck, python-can's readers)
on the same inputs and asserts the same results. Timings are in scripts/bench, not here."""
