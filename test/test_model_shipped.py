"""Tests of the shipped checkpoint: what the node loads, its training settings, its prior."""

from pathlib import Path

from lc_predictor.model.checkpoint import ModelError
from lc_predictor.model.dataset import WINDOW_RESTART_STEPS, WINDOW_STEPS
from lc_predictor.model.features import layout_features, LAYOUTS
from lc_predictor.model.inference import pad_histories, Predictor
from lc_predictor.model.prior import lk_logit_offset
from lc_predictor.offline_pipeline import DEFAULT_MODEL
import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
MODELS = ROOT / 'lc_predictor' / 'models'
SHIPPED = MODELS / 'lane_change_lstm.pt'


@pytest.fixture(scope='module')
def predictor():
    return Predictor.from_checkpoint(SHIPPED)


@pytest.fixture(scope='module')
def node_params():
    """Return the parameters the nodes run with (config/lc_predictor.yaml)."""
    config = yaml.safe_load((ROOT / 'config' / 'lc_predictor.yaml').read_text())
    return {node: section['ros__parameters'] for node, section in config.items()}


def _windows(predictor, n: int, seed: int) -> np.ndarray:
    """Return n random raw windows around the training distribution."""
    norm = predictor.loaded.normalisation
    rng = np.random.default_rng(seed)
    return (norm.mean + norm.std * rng.normal(size=(n, predictor.steps, len(norm.mean)))
            ).astype(np.float32)


def test_shipped_checkpoint_is_the_default_small_and_of_the_current_layout(predictor):
    assert DEFAULT_MODEL.resolve() == SHIPPED.resolve()
    assert SHIPPED.stat().st_size < 5e6
    # the node builds its features by these names: they must be today's layout definition
    assert predictor.loaded.layout in LAYOUTS
    assert predictor.feature_names == layout_features(predictor.loaded.layout)
    assert predictor.steps == WINDOW_STEPS


@pytest.mark.parametrize('other', sorted(LAYOUTS))
def test_shipped_checkpoint_refuses_another_layout(predictor, other):
    if other == predictor.loaded.layout:
        assert Predictor.from_checkpoint(SHIPPED, layout_features(other)).feature_names == \
            predictor.feature_names
        return
    with pytest.raises(ModelError, match='layout'):
        Predictor.from_checkpoint(SHIPPED, layout_features(other))


def test_shipped_model_was_trained_with_the_node_settings(predictor, node_params):
    training = predictor.loaded.training
    estimator, node = training['estimator'], node_params['estimator']
    # the estimator settings in full (model.sources.estimator_key)
    for key in ('politeness', 'b_safe_mps2', 'forget_after_s'):
        assert estimator[key] == node[key], key
    for key in ('population', 'generations', 'use_clustering', 'refit_period', 'regime_steps'):
        assert estimator['config'][key] == node[key], key
    # the nodes carry the windows of the model's rule (restarting every 10 frames)
    assert predictor.loaded.restart_steps == WINDOW_RESTART_STEPS
    # the node predicts from min_history_steps on; training saw histories that short
    assert training['config']['min_history'] <= node_params['predictor']['min_history_steps']
    assert training['split']['shared_vehicles'] == 0


def test_shipped_model_pads_short_and_cuts_long_histories(predictor):
    windows = _windows(predictor, 3, seed=0)
    long = np.concatenate([_windows(predictor, 1, seed=1)[0, :15], windows[2]])
    histories = [windows[0, -10:], windows[1, -17:], long]
    padded, length = pad_histories(histories, predictor.steps)
    p = predictor.predict(padded, length)
    for k, history in enumerate(histories):
        alone = predictor.predict(history[None, -predictor.steps:])
        np.testing.assert_allclose(p[k], alone[0], atol=1e-5)
    # the steps cut from the 45-step history do not matter, the window's do
    np.testing.assert_allclose(p[2], predictor.predict(windows[2:3])[0], atol=1e-5)
    assert np.abs(p[0] - predictor.predict(windows[0:1])[0]).max() > 1e-4


def test_shipped_prior_correction_matches_its_training_sampling(predictor):
    """
    Check that the shipped LK logit is raised by log(LK stride) of its own training data.

    Training kept one LK window in ``lk_stride`` frames and every lane-change window, the node
    predicts on every frame; the offset is exact for unweighted training only. What the offset
    does to the logits is tested in ``test_model_prior.py``.
    """
    training = predictor.loaded.training
    prior = training['prior_correction']
    assert prior['lk_stride'] == training['lk_stride'] > 1
    assert prior['lk_logit_offset'] == pytest.approx(lk_logit_offset(training['lk_stride']))
    assert training['config']['class_weighting'] == 'none'
    assert training['class_weights'] == [1.0, 1.0, 1.0]


def test_report_and_plots_ship_with_the_model():
    report = (MODELS / 'REPORT.md').read_text()
    assert 'SUMO' in report and 'lane_change_lstm.pt' in report
    for png in MODELS.glob('*.png'):
        assert png.stat().st_size < 150_000, png
        assert f'({png.name})' in report
    # real data: the report states figures (numbers) only; plots of it stay in reports/
    assert not [png.name for png in MODELS.glob('*.png')
                if 'acceptance' in png.name or 'dev' in png.name]
