"""Scenario files generated once per test session (each scenario and format at most once)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from rollcan.sim.scenarios import ScenarioFiles, generate

ScenarioFactory = Callable[..., ScenarioFiles]


@pytest.fixture(scope="session")
def scenario_files(tmp_path_factory: pytest.TempPathFactory) -> ScenarioFactory:
    """scenario_files(name, fmt="log", seed=0) -> ScenarioFiles, cached for the session."""
    cache: dict[tuple[str, str, int], ScenarioFiles] = {}

    def get(name: str, fmt: str = "log", seed: int = 0) -> ScenarioFiles:
        key = (name, fmt, seed)
        if key not in cache:
            out: Path = tmp_path_factory.mktemp(f"{name}-{fmt}-{seed}")
            cache[key] = generate(name, out, seed=seed, fmt=fmt)
        return cache[key]

    return get
