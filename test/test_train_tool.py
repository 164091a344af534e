"""Tests of the training tool's shipping rule (tools/train_shipped_model.py)."""

from dataclasses import dataclass, field, fields
import importlib.util
from pathlib import Path

from conftest import write_tiny_checkpoint
from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.model.checkpoint import load_checkpoint
from lc_predictor.model.sources import RECORDING_VEHICLE_ID_STRIDE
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
    path = write_tiny_checkpoint(tmp_path / 'model.pt', 'P_C',
                                 training={'selection': 'P_C sim',
                                           'estimator': tool.NODE_ESTIMATOR})
    assert tool.old_model_unfair(load_checkpoint(path)) == ''
    # every GA setting is in the key, not a hand-picked few
    assert set(tool.NODE_ESTIMATOR['config']) == {f.name for f in fields(EstimatorConfig)}


def test_paired_macro_f1_difference(tool):
    rng = np.random.default_rng(0)
    cluster = np.repeat(np.arange(40), 25)
    y = rng.integers(0, 3, cluster.size)
    good = np.where(rng.random(cluster.size) < 0.8, y, (y + 1) % 3)
    bad = np.where(rng.random(cluster.size) < 0.4, y, (y + 1) % 3)
    same = tool.macro_f1_difference(y, good, good, cluster, bootstrap=50)
    assert same['difference'] == 0.0 and same['ci95'] == [0.0, 0.0]
    better = tool.macro_f1_difference(y, good, bad, cluster, bootstrap=50)
    f1 = tool.metrics.classification_scores
    assert better['difference'] == pytest.approx(f1(y, good)['macro_f1'] - f1(y, bad)['macro_f1'])
    assert 0.0 < better['ci95'][0] <= better['difference'] <= better['ci95'][1]
    worse = tool.macro_f1_difference(y, bad, good, cluster, bootstrap=50)
    assert worse['difference'] == pytest.approx(-better['difference'])
    assert worse['ci95'] == pytest.approx([-better['ci95'][1], -better['ci95'][0]])
    assert 'ci95' not in tool.macro_f1_difference(y, good, bad, cluster, bootstrap=0)


def _scored(change_recall: float, macro_f1: float) -> dict:
    return {'macro_f1': macro_f1, 'ci95': {'macro_f1': [macro_f1 - 0.05, macro_f1 + 0.05]},
            'recall': [change_recall, change_recall, 0.9], 'auc': [0.8, 0.7, 0.75]}


def test_characteristics_lines_say_what_the_interval_shows(tool):
    scores = {'P_A tuned': _scored(0.0, 0.325), 'P_B tuned': _scored(0.0, 0.325),
              'P_C tuned': _scored(0.5, 0.64), 'P_D tuned': _scored(0.5, 0.60)}
    help_ = {'P_C vs P_D': {'difference': 0.04, 'ci95': [0.01, 0.07]},
             'P_A vs P_B': {'difference': 0.0, 'ci95': [-0.01, 0.01]}}
    text = '\n'.join(tool.characteristics_lines(scores, help_))
    p_c = next(line for line in text.splitlines() if line.startswith('**P_C vs P_D'))
    p_a = next(line for line in text.splitlines() if line.startswith('**P_A vs P_B'))
    assert '+0.040 [0.010, 0.070]' in p_c and 'the characteristics help' in p_c
    assert 'collapse' not in p_c
    assert 'holds 0' in p_a and 'P_A and P_B collapse to lane keeping' in p_a
    assert 'no measurable effect' not in p_a  # a collapsed pair says nothing of the effect
    for ci in ([-0.01, 0.01], [float('nan'), float('nan')]):  # no finite resample: holds 0
        even = '\n'.join(tool.characteristics_lines(
            scores, {'P_C vs P_D': {'difference': 0.0, 'ci95': ci}}))
        assert 'holds 0, no measurable effect of the characteristics' in even, ci
    hurt = {'P_C vs P_D': {'difference': -0.04, 'ci95': [-0.07, -0.01]}}
    assert 'the characteristics hurt' in '\n'.join(tool.characteristics_lines(scores, hurt))
    assert not tool.characteristics_lines({'P_C tuned': scores['P_C tuned']}, {})
    # --bootstrap 0 scores carry no intervals: the paragraph says the figures without them
    bare = {name: {k: v for k, v in s.items() if k != 'ci95'} for name, s in scores.items()}
    assert 'macro-F1 0.640 vs 0.600; AUC' in '\n'.join(tool.characteristics_lines(bare, {}))


def test_reuse_keeps_only_checkpoints_of_this_split(tool, tmp_path):
    split = {'train_vehicles': 3, 'test_windows': [1, 2, 3]}
    training = {'split': split, 'estimator': tool.NODE_ESTIMATOR, 'input_mode': 'tracker'}
    path = write_tiny_checkpoint(tmp_path / 'model_P_D_s0.pt', 'P_D', training=training)
    assert tool.reuse_mismatch(path, training) == ''
    assert tool.reuse_mismatch(path, dict(training, split=dict(split, train_vehicles=4))) == \
        'other split'
    assert 'input_mode' in tool.reuse_mismatch(path, dict(training, input_mode='as-recorded'))
    assert tool.reuse_mismatch(tmp_path / 'model_P_D_s1.pt', training) == 'missing'


def test_learning_curve_trains_on_fewer_recordings_and_scores_every_window(tool):
    """Each fraction fits on a share of the training folds and predicts all held-out windows."""
    from argparse import Namespace

    from lc_predictor.model.train import synthetic_dataset, train_model, TrainConfig
    data = synthetic_dataset(48, 'P_C', seed=5, frames=60, lk_stride=5)
    data.vehicle_id = data.vehicle_id + (data.vehicle_id % 8) * RECORDING_VEHICLE_ID_STRIDE
    initial, _ = train_model(data, 'P_C', TrainConfig(epochs=1, hidden_size=8,
                                                      max_epoch_windows=64), progress=False)
    args = Namespace(folds=2, tune_epochs=1, tune_lr=3e-4, tune_epoch_windows=64, threads=1,
                     workers=1, learning_curve_seed=0)
    out, epochs, used = tool.cross_validate(data, {'P_C': initial}, args, None,
                                            {'P_C': [0.5, 0.25]})
    assert sorted(out) == [('P_C', 0.25), ('P_C', 0.5), ('P_C', 1.0)]
    assert [u['dev_recordings'] for u in used[('P_C', 1.0)]] == [4, 4]
    assert [u['dev_recordings'] for u in used[('P_C', 0.5)]] == [2, 2]
    assert [u['dev_recordings'] for u in used[('P_C', 0.25)]] == [1, 1]
    for p, _, _ in out.values():
        np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-6)  # every window predicted
    assert not np.allclose(out[('P_C', 0.25)][0], out[('P_C', 1.0)][0])
    alone, _, _ = tool.cross_validate(data, {'P_C': initial}, args, None)
    np.testing.assert_array_equal(alone[('P_C', 1.0)][0], out[('P_C', 1.0)][0])
    curve = tool.learning_curve_scores(out, used, 'P_C', [0.5, 0.25], data, bootstrap=5)
    assert [row['fraction'] for row in curve] == [0.25, 0.5, 1.0]
    assert curve[0]['per_fold']['dev_recordings'] == 1.0
    lines = tool.learning_curve_lines(curve, 'P_C', args)
    assert sum(line.startswith('| 0.25 |') for line in lines) == 1
