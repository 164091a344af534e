"""Tests of the training tool's shipping rule (tools/train_shipped_model.py)."""

from dataclasses import dataclass, field
import importlib.util
from pathlib import Path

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
