"""Tests of the training options: class weighting, dropout, history augmentation, budgets."""

from lc_predictor.model.dataset import split_vehicles
from lc_predictor.model.features import layout_features
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.train import _history_length, lateral_noise, synthetic_dataset
from lc_predictor.model.train import train_model
from lc_predictor.model.train import TrainConfig
import numpy as np
import pytest
import torch


@pytest.fixture(scope='module')
def data():
    return synthetic_dataset(60, 'P_B', seed=2, frames=70, lk_stride=4)


def test_dropout_is_active_in_training_only():
    set_deterministic(0)
    model = LaneChangeLSTM(4, hidden_size=16, dropout=0.5)
    x = torch.randn(6, 30, 4)
    model.train()
    assert not torch.equal(model(x), model(x))
    model.eval()
    assert torch.equal(model(x), model(x))
    # no weights of its own: a checkpoint of a dropout model loads into a plain one
    assert set(model.state_dict()) == set(LaneChangeLSTM(4, hidden_size=16).state_dict())


def test_history_length_draws_stay_within_bounds():
    rng = np.random.default_rng(0)
    config = TrainConfig(short_fraction=0.5, min_history=10)
    draws = np.array([_history_length(rng, 30, config) for _ in range(2000)])
    assert draws.min() == 10 and draws.max() == 30
    assert 0.4 < np.mean(draws < 30) < 0.6
    never = TrainConfig(short_fraction=0.0)
    assert {_history_length(rng, 30, never) for _ in range(50)} == {30}


def test_class_weighting_options_and_budgets(data):
    train = data.select(split_vehicles(data.vehicle_id, 0.75, seed=0)[0])
    base = {'epochs': 2, 'patience': 2, 'hidden_size': 16, 'max_epoch_windows': 300,
            'max_val_windows': 50, 'seed': 1}
    plain, log = train_model(train, 'P_B', TrainConfig(**base), progress=False)
    weighted, _ = train_model(train, 'P_B', TrainConfig(**base, class_weighting='inverse'),
                              progress=False)
    assert plain.training['class_weights'] == [1.0, 1.0, 1.0]
    counts = np.array(weighted.training['fit_windows'], dtype=float)
    w = np.array(weighted.training['class_weights'])
    # inverse frequency: weight x count is the same for every class
    np.testing.assert_allclose(w * counts, (w * counts)[0], rtol=1e-5)
    assert sum(plain.training['val_windows']) == 50
    assert all(np.isfinite(e['val_loss']) for e in log)
    with pytest.raises(ValueError, match='class weighting'):
        train_model(train, 'P_B', TrainConfig(**base, class_weighting='sqrt'), progress=False)


def test_lateral_noise_has_the_configured_spread_and_consistent_speed():
    config = TrainConfig(lateral_bias_m=0.5, lateral_wobble_m=0.3, lateral_speed_noise_mps=0.0)
    noise = lateral_noise(np.random.default_rng(1), 4000, 30, config)
    assert noise.shape == (4000, 30, 2) and noise.dtype == np.float32
    offset, speed = noise[:, :, 0], noise[:, :, 1]
    assert abs(np.std(offset[:, 0]) - np.sqrt(0.5 ** 2 + 0.3 ** 2 / 6)) < 0.03
    # without white noise the lateral speed is the derivative of the offset
    derivative = np.diff(offset, axis=1) / 0.1
    midpoint = (speed[:, 1:] + speed[:, :-1]) / 2
    np.testing.assert_allclose(derivative, midpoint, atol=0.01)
    quiet = TrainConfig(lateral_bias_m=0.0, lateral_wobble_m=0.0, lateral_speed_noise_mps=0.0)
    assert not lateral_noise(np.random.default_rng(2), 10, 30, quiet).any()


def test_lateral_noise_reaches_only_layouts_with_lateral_features():
    data = synthetic_dataset(30, 'P_C', seed=3, frames=60, lk_stride=4)
    config = TrainConfig(epochs=1, hidden_size=8, max_epoch_windows=64, max_val_windows=32)
    _, noisy = train_model(data, 'P_C', config, progress=False)
    quiet = TrainConfig(**dict(vars(config), lateral_bias_m=0.0, lateral_wobble_m=0.0,
                               lateral_speed_noise_mps=0.0))
    _, clean = train_model(data, 'P_C', quiet, progress=False)
    assert noisy[0]['val_loss'] != clean[0]['val_loss']
    # a layout without the lateral features trains the same with or without the noise
    p_a = data.project(layout_features('P_A'))
    _, with_noise = train_model(p_a, 'P_A', config, progress=False)
    _, without = train_model(p_a, 'P_A', quiet, progress=False)
    assert with_noise == without
