"""Shared fixtures for the gateway tests."""

from __future__ import annotations

import itertools

import pytest

from rollcan.gateway.config import GatewayConfig, default_config, with_bus

_channels = itertools.count()


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    """A virtual-bus channel name no other test uses."""
    return f"rollcan-test-{request.node.name}-{next(_channels)}"


@pytest.fixture(scope="session")
def project_config() -> GatewayConfig:
    """The no-config setup on python-can's virtual bus (in-process, a channel per test)."""
    return with_bus(default_config(), interface="virtual")
