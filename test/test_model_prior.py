"""Tests of the every-frame prior correction: what it does to the logits, and what it refuses."""

import math

from lc_predictor.maneuvers import LANE_KEEP
from lc_predictor.model.checkpoint import LoadedModel
from lc_predictor.model.dataset import build_windows
from lc_predictor.model.features import layout_features, Normalisation
from lc_predictor.model.inference import Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.prior import lk_logit_offset, prior_corrected
from lc_predictor.model.synthetic import synthetic_scene
import numpy as np
import pytest
import torch


def _loaded(n_features: int = 4) -> LoadedModel:
    set_deterministic(0)
    names = tuple(f'f{i}' for i in range(n_features))
    norm = Normalisation(np.zeros(n_features, np.float32), np.ones(n_features, np.float32))
    return LoadedModel(LaneChangeLSTM(n_features, hidden_size=8).eval(), norm, names, 'test',
                       3.0, 30, {'lk_stride': 10}, {})


def _logits(loaded: LoadedModel, windows: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return loaded.model(torch.from_numpy(windows)).double().numpy()


def test_lk_logit_rises_by_log_stride_and_the_lk_odds_by_the_stride():
    base = _loaded()
    windows = np.random.default_rng(0).normal(size=(6, 30, 4)).astype(np.float32)
    corrected = prior_corrected(base, 10)
    shift = _logits(corrected, windows) - _logits(base, windows)
    np.testing.assert_allclose(shift[:, LANE_KEEP], math.log(10), atol=1e-6)
    np.testing.assert_allclose(np.delete(shift, LANE_KEEP, axis=1), 0.0, atol=1e-6)
    p, q = Predictor(base).predict(windows), Predictor(corrected).predict(windows)
    # Bayes' rule with LK ten times as frequent: P(LK) / P(LC) grows tenfold, LCL : LCR stays
    np.testing.assert_allclose((q[:, LANE_KEEP] / q[:, 0]) / (p[:, LANE_KEEP] / p[:, 0]), 10.0,
                               rtol=1e-5)
    np.testing.assert_allclose(q[:, 0] / q[:, 1], p[:, 0] / p[:, 1], rtol=1e-5)
    assert corrected.training['prior_correction']['lk_stride'] == 10
    assert corrected.training['prior_correction']['lk_logit_offset'] == math.log(10)
    assert corrected.training['lk_stride'] == 10
    # the input model is untouched
    assert 'prior_correction' not in base.training
    np.testing.assert_array_equal(Predictor(base).predict(windows), p)


def test_stride_one_changes_nothing():
    base = _loaded()
    windows = np.random.default_rng(1).normal(size=(3, 30, 4)).astype(np.float32)
    np.testing.assert_array_equal(_logits(prior_corrected(base, 1), windows),
                                  _logits(base, windows))


def test_refuses_a_stride_below_one_and_a_second_correction():
    with pytest.raises(ValueError, match='lk_stride'):
        lk_logit_offset(0)
    with pytest.raises(ValueError, match='lk_stride'):
        prior_corrected(_loaded(), 0)
    with pytest.raises(ValueError, match='already'):
        prior_corrected(prior_corrected(_loaded(), 10), 10)


def test_the_dataset_keeps_one_lk_window_in_lk_stride_and_every_lane_change():
    """The sampling the offset undoes: LK is lk_stride times rarer than on every frame."""
    scene = synthetic_scene(30, 120, seed=2)
    names = layout_features('P_B')
    every = build_windows(scene.nbh, None, scene.label, scene.time_to_lane_change, names,
                          lk_stride=1)
    sampled = build_windows(scene.nbh, None, scene.label, scene.time_to_lane_change, names,
                            lk_stride=10)
    assert sampled.lk_stride == 10
    lc_every, lc_sampled = every.label != LANE_KEEP, sampled.label != LANE_KEEP
    assert lc_every.sum() > 0
    np.testing.assert_array_equal(sampled.window_rows[lc_sampled], every.window_rows[lc_every])
    ratio = (~lc_every).sum() / (~lc_sampled).sum()
    assert ratio == pytest.approx(10.0, rel=0.05)
