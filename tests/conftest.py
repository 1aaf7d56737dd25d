"""Settings for every test: the hypothesis profiles of the property tests.

"rollcan" (the default): 300 examples a property, no deadline (a shared CI machine stalls
threads for 100 ms and more), derandomised so that a CI run is reproducible, and no
example database in the checkout. `pytest --hypothesis-profile=explore` searches wider
(5,000 random examples a property) for a session spent looking for bugs.
"""

from __future__ import annotations

from hypothesis import HealthCheck, settings

settings.register_profile(
    "rollcan",
    max_examples=300,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile(
    "explore", parent=settings.get_profile("rollcan"), max_examples=5000, derandomize=False
)
settings.load_profile("rollcan")
