"""Settings for every test: the hypothesis profiles of the property tests, and the
simulator's scenarios run once a session.

Every test runs with XDG_RUNTIME_DIR in the session's temporary folder and without
RUNTIME_DIRECTORY: a daemon a test starts with no stats_file writes its stats file there,
never in the user's own folder.

"rollcan" (the default): 300 examples a property, no deadline (a shared CI machine stalls
threads for 100 ms and more), derandomised so that a CI run is reproducible, and no
example database in the checkout. `pytest --hypothesis-profile=explore` searches wider
(5,000 random examples a property) for a session spent looking for bugs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from hypothesis import HealthCheck, settings

if TYPE_CHECKING:  # the `sim` extra, imported by the fixtures that use it
    from rollcan.sim.scenarios import ScenarioFiles, ScenarioRun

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


@pytest.fixture(scope="session", autouse=True)
def _own_runtime_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    # Session-wide and autouse: set before any other session fixture runs a daemon.
    folder = tmp_path_factory.mktemp("xdg-runtime")
    folder.chmod(0o700)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("XDG_RUNTIME_DIR", str(folder))
        patch.delenv("RUNTIME_DIRECTORY", raising=False)
        yield


@pytest.fixture(scope="session", autouse=True)
def shared_simulator_runs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One folder of the simulator's runs for the session: a run the studies' worker
    processes or `plant_run` simulated is not simulated again (it takes 5-40 s)."""
    from rollcan.studies import accuracy

    accuracy.SIM_CACHE = tmp_path_factory.mktemp("simulator-runs")
    return accuracy.SIM_CACHE


@pytest.fixture(scope="session")
def plant_run(shared_simulator_runs: Path) -> Callable[[str], ScenarioRun]:
    """plant_run(name) -> the scenario simulated on the default vehicle, once a session:
    tests measure one run with their own sensor models and seeds (write_scenario)."""
    from rollcan.sim.scenarios import run_scenario

    runs: dict[str, ScenarioRun] = {}

    def get(name: str) -> ScenarioRun:
        if name not in runs:
            runs[name] = run_scenario(name, cache=shared_simulator_runs)
        return runs[name]

    return get


@pytest.fixture(scope="session")
def scenario_files(
    plant_run: Callable[[str], ScenarioRun], tmp_path_factory: pytest.TempPathFactory
) -> Callable[..., ScenarioFiles]:
    """scenario_files(name, fmt="log", seed=0) -> ScenarioFiles, written once a session."""
    from rollcan.sim.scenarios import write_scenario

    files: dict[tuple[str, str, int], ScenarioFiles] = {}

    def get(name: str, fmt: str = "log", seed: int = 0) -> ScenarioFiles:
        key = (name, fmt, seed)
        if key not in files:
            out: Path = tmp_path_factory.mktemp(f"{name}-{fmt}-{seed}")
            files[key] = write_scenario(plant_run(name), out, seed, fmt)
        return files[key]

    return get
