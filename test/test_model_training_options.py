"""Tests of the training options: class weighting, dropout, history augmentation, budgets."""

import numpy as np
import pytest
import torch

from lc_predictor.model.dataset import split_vehicles
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.train import _history_length, synthetic_dataset, train_model
from lc_predictor.model.train import TrainConfig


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
