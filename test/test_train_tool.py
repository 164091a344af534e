"""Tests of the training tool's shipping rule (tools/train_shipped_model.py)."""

from dataclasses import dataclass, field, fields
import importlib.util
from pathlib import Path

from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.model.checkpoint import load_checkpoint, LoadedModel, save_checkpoint
from lc_predictor.model.features import layout_features, Normalisation
from lc_predictor.model.lstm import LaneChangeLSTM
import numpy as np
import pytest


@pytest.fixture(scope='module')
def tool():
    """Load the training tool as a module."""
    path = Path(__file__).resolve().parents[1] / 'tools' / 'train_shipped_model.py'
    spec = importlib.util.spec_from_file_location('train_shipped_model', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@dataclass
class Old:
    """The part of a LoadedModel the rule reads."""

    training: dict = field(default_factory=dict)


def test_a_model_tuned_on_all_dev_is_no_bar(tool):
    """Its dev figures are in-sample: shipping does not wait for a CV score to beat them."""
    old = Old({'selection': 'P_C tuned', 'estimator': tool.NODE_ESTIMATOR})
    assert 'in-sample' in tool.old_model_unfair(old)


def test_a_model_of_other_estimator_settings_is_no_bar(tool):
    """A model trained on other characteristics than the nodes publish is no bar either."""
    other = dict(tool.NODE_ESTIMATOR, config='EstimatorConfig() defaults (population 24)')
    assert 'estimator' in tool.old_model_unfair(Old({'selection': 'P_C sim',
                                                     'estimator': other}))


def test_a_comparable_model_is_a_bar(tool):
    """A simulation-only model with today's estimator settings must be beaten."""
    assert tool.old_model_unfair(Old({'selection': 'P_C sim',
                                      'estimator': tool.NODE_ESTIMATOR})) == ''
    assert tool.old_model_unfair(None) == ''


def test_a_saved_model_of_the_node_settings_is_a_bar_once_loaded(tool, tmp_path):
    """The estimator entry compares equal after the checkpoint's JSON round trip (tuples)."""
    names = layout_features('P_C')
    norm = Normalisation(np.zeros(len(names), np.float32), np.ones(len(names), np.float32))
    model = LoadedModel(LaneChangeLSTM(len(names)).eval(), norm, names, 'P_C', 3.0, 30,
                        {'selection': 'P_C sim', 'estimator': tool.NODE_ESTIMATOR}, {})
    save_checkpoint(tmp_path / 'model.pt', model)
    assert tool.old_model_unfair(load_checkpoint(tmp_path / 'model.pt')) == ''
    # every GA setting is in the key, not a hand-picked few
    assert set(tool.NODE_ESTIMATOR['config']) == {f.name for f in fields(EstimatorConfig)}
