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


def write_tiny_checkpoint(path: Path, layout: str, norm=None, training: dict | None = None
                          ) -> Path:
    """
    Write a tiny untrained checkpoint of ``layout`` (seeded weights) and return its path.

    :param norm: its Normalisation; None: zero mean, unit scale.
    :param training: its training metadata (None: empty).
    """
    import numpy as np

    from lc_predictor.model.checkpoint import LoadedModel, save_checkpoint
    from lc_predictor.model.features import layout_features, Normalisation
    from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
    set_deterministic(0)
    names = layout_features(layout)
    if norm is None:
        norm = Normalisation(np.zeros(len(names), np.float32), np.ones(len(names), np.float32))
    save_checkpoint(path, LoadedModel(LaneChangeLSTM(len(names), hidden_size=16).eval(),
                                      norm, names, layout, 3.0, 30, dict(training or {}), {}))
    return path


@pytest.fixture(scope='session')
def tiny_model_path(tmp_path_factory) -> Path:
    """Write a tiny untrained P_A checkpoint (the node's layout) and return its path."""
    return write_tiny_checkpoint(tmp_path_factory.mktemp('model') / 'tiny.pt', 'P_A')
