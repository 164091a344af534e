"""Shared pytest fixtures: DDS isolation and access to the real data in ../shared."""

import os
from pathlib import Path

from lc_predictor.shared_data import shared_file
import pytest

# DDS traffic of the tests stays on this machine.
os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')


def require_shared(*parts: str) -> Path:
    """Return a file of ../shared, skipping the test when it is absent (failing under CI=true)."""
    path = shared_file(*parts)
    if not path.exists():
        message = f'real data not found: {path} (set LC_PREDICTOR_SHARED to its folder)'
        if os.environ.get('CI') == 'true':
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture
def shared_path():
    """Give tests the require_shared function."""
    return require_shared
