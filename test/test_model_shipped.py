"""Tests of the shipped checkpoint: loads as the node loads it, small, node settings, report."""

from pathlib import Path

from lc_predictor.model.features import layout_features, LAYOUTS
from lc_predictor.model.inference import pad_histories, Predictor
import numpy as np
import pytest

MODELS = Path(__file__).resolve().parents[1] / 'lc_predictor' / 'models'
SHIPPED = MODELS / 'lane_change_lstm.pt'


@pytest.fixture(scope='module')
def predictor():
    return Predictor.from_checkpoint(SHIPPED)


def test_shipped_checkpoint_is_small_and_of_a_known_layout(predictor):
    assert SHIPPED.stat().st_size < 5e6
    assert predictor.loaded.layout in LAYOUTS
    assert predictor.feature_names == layout_features(predictor.loaded.layout)
    assert predictor.steps == 30 and predictor.loaded.horizon_s == 3.0
    # the node's default loading path refuses another layout
    Predictor.from_checkpoint(SHIPPED, layout_features(predictor.loaded.layout))


def test_shipped_model_used_the_node_estimator_settings(predictor):
    training = predictor.loaded.training
    assert training['estimator']['politeness'] == 0.35
    assert training['estimator']['b_safe'] == 4.0
    assert training['estimator']['stale_after_s'] == 1.0
    assert training['split']['shared_vehicles'] == 0
    assert training['config']['class_weighting'] == 'none'
    assert 'selection' in training


def test_shipped_model_predicts_short_and_full_histories(predictor):
    rng = np.random.default_rng(0)
    n = len(predictor.feature_names)
    norm = predictor.loaded.normalisation
    histories = [norm.mean + norm.std * rng.normal(size=(h, n)).astype(np.float32)
                 for h in (10, 17, 30, 45)]
    windows, length = pad_histories(histories, predictor.steps)
    p = predictor.predict(windows, length)
    assert p.shape == (4, 3) and np.isfinite(p).all()
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-9)


def test_report_and_plots_ship_with_the_model():
    report = (MODELS / 'REPORT.md').read_text()
    assert 'SUMO' in report and 'lane_change_lstm.pt' in report
    for png in MODELS.glob('*.png'):
        assert png.stat().st_size < 150_000, png
        assert f'({png.name})' in report
    # figures of real data stay out of the repository
    assert 'commonroad' not in report.lower() and 'US-101' not in report
