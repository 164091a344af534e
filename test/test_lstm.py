"""Tests of the LSTM: normalised softmax output, padding, a tiny training run."""

from lc_predictor.model.checkpoint import LoadedModel, ModelError
from lc_predictor.model.dataset import split_vehicles
from lc_predictor.model.features import layout_features, Normalisation
from lc_predictor.model.inference import pad_histories, Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.train import synthetic_dataset, train_model, TrainConfig
import numpy as np
import pytest
import torch


def _predictor(n_features=5, seed=0):
    set_deterministic(seed)
    model = LaneChangeLSTM(n_features).eval()
    norm = Normalisation(np.zeros(n_features, np.float32), np.full(n_features, 2.0, np.float32))
    names = tuple(f'f{i}' for i in range(n_features))
    return Predictor(LoadedModel(model, norm, names, 'test', 3.0, 30, {}, {}))


def test_probabilities_are_the_softmax_of_the_normalised_window():
    set_deterministic(0)
    model = LaneChangeLSTM(3, hidden_size=8).eval()
    mean, std = np.array([10.0, -2.0, 0.5], np.float32), np.array([4.0, 0.5, 2.0], np.float32)
    predictor = Predictor(LoadedModel(model, Normalisation(mean, std), ('x', 'y', 'z'), 'test',
                                      3.0, 30, {}, {}))
    x = np.random.default_rng(0).normal(5.0, 3.0, (4, 30, 3))
    with torch.no_grad():
        logits = model(torch.tensor((x - mean) / std, dtype=torch.float32)).double().numpy()
    expected = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    np.testing.assert_allclose(predictor.predict(x), expected, rtol=1e-6)
    # an unknown (NaN or infinite) feature reads as its training mean
    broken = x.copy()
    broken[0, 5, 1], broken[1, :, 2], broken[2, -1, 0] = np.nan, np.inf, -np.inf
    filled = x.copy()
    filled[0, 5, 1], filled[1, :, 2], filled[2, -1, 0] = mean[1], mean[2], mean[0]
    np.testing.assert_allclose(predictor.predict(broken), predictor.predict(filled), atol=1e-6)
    assert predictor.predict(np.zeros((0, 30, 3))).shape == (0, 3)
    with pytest.raises(ModelError, match='features'):
        predictor.predict(np.zeros((1, 30, 4)))
    with pytest.raises(ValueError, match='steps'):
        predictor.predict(np.zeros((1, 31, 3)))


def test_padding_is_ignored_and_equals_the_short_window():
    predictor = _predictor()
    rng = np.random.default_rng(1)
    history = rng.normal(size=(7, 5))
    windows, length = pad_histories([history, rng.normal(size=(40, 5))], 30)
    assert length.tolist() == [7, 30]
    garbage = windows.copy()
    garbage[0, :23] = 1e3
    p_pad = predictor.predict(windows, length)
    np.testing.assert_allclose(predictor.predict(garbage, length), p_pad, atol=1e-12)
    np.testing.assert_allclose(predictor.predict(history[None]), p_pad[:1], atol=1e-6)
    with pytest.raises(ValueError):
        predictor.predict(windows, np.array([0, 30]))


def test_seeded_training_is_deterministic_and_beats_chance():
    data = synthetic_dataset(140, 'P_A', seed=7, frames=90, lk_stride=3)
    train_mask, test_mask = split_vehicles(data.vehicle_id, 0.75, seed=0)
    config = TrainConfig(seed=3, epochs=6, patience=3, batch_size=64, class_weighting='inverse',
                         short_fraction=0.0, dropout=0.0)
    loaded, log = train_model(data.select(train_mask), 'P_A', config, progress=False)
    again, log_again = train_model(data.select(train_mask), 'P_A', config, progress=False)
    assert log == log_again
    for a, b in zip(loaded.model.state_dict().values(), again.model.state_dict().values()):
        assert torch.equal(a, b)
    test = data.select(test_mask)
    p = Predictor(loaded).predict(test.windows())
    predicted = p.argmax(axis=1)
    recall = np.array([np.mean(predicted[test.label == c] == c) for c in range(3)])
    assert loaded.feature_names == layout_features('P_A')
    # chance is 1/3 per class; LC windows far from the change carry almost no cue yet
    assert recall.mean() > 0.65 and recall.min() > 0.45, recall
