"""Shared fixtures for the gateway tests."""

from __future__ import annotations

import itertools

import pytest

from rollcan.gateway.config import GatewayConfig, default_config

_channels = itertools.count()


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    """A virtual-bus channel name no other test uses."""
    return f"rollcan-test-{request.node.name}-{next(_channels)}"


@pytest.fixture(scope="session")
def project_config() -> GatewayConfig:
    return default_config()
