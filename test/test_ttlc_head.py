"""Tests of the time-to-lane-change head: bins, joint training, checkpoints, inference."""

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.model.checkpoint import load_checkpoint, LoadedModel, ModelError
from lc_predictor.model.checkpoint import save_checkpoint
from lc_predictor.model.dataset import split_vehicles
from lc_predictor.model.features import layout_features, Normalisation
from lc_predictor.model.inference import Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.train import synthetic_dataset, train_model, TrainConfig
from lc_predictor.model.ttlc import bin_edges, bin_targets, expected_time, ttlc_errors
import numpy as np
import pytest
import torch


def test_bins_targets_and_expected_time_by_hand():
    edges = bin_edges(3.0)
    np.testing.assert_allclose(edges, [0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0])
    t = np.array([0.1, 0.5, 2.99, 3.0, -1.0, 1.2])
    y = np.array([LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT,
                  LANE_KEEP, LANE_KEEP])
    assert bin_targets(t, y, edges).tolist() == [0, 1, 5, 5, -1, -1]
    p = np.zeros((2, 6))
    p[0, 2] = 1.0  # all mass on [1.0, 1.5)
    p[1, [0, 5]] = 0.5  # half on 0.25 s, half on 2.75 s
    mean, sd = expected_time(p, edges)
    np.testing.assert_allclose(mean, [1.25, 1.5])
    np.testing.assert_allclose(sd, [0.0, 1.25])
    with pytest.raises(ValueError):
        bin_edges(2.75)


def test_errors_use_true_changes_only():
    t = np.array([1.0, 2.0, -1.0, 0.5])
    y = np.array([LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP, LANE_KEEP])
    out = ttlc_errors(np.array([2.0, 2.0, 9.0, 9.0]), t, y, spread_s=np.array([0.5, 0.1, 1, 1]))
    assert out['count'] == 2
    assert out['rmse'] == pytest.approx(np.sqrt(0.5)) and out['bias'] == pytest.approx(0.5)
    assert out['within_1sd'] == 0.5
    assert [b['count'] for b in out['by_true_time']] == [1, 1]


@pytest.fixture(scope='module')
def trained():
    data = synthetic_dataset(160, 'P_C', seed=3, frames=90, lk_stride=5)
    train, test = split_vehicles(data.vehicle_id, 0.75, seed=0)
    config = TrainConfig(epochs=10, hidden_size=32, patience=10, ttlc_weight=1.0)
    loaded, _ = train_model(data.select(train), 'P_C', config, progress=False)
    return loaded, data.select(test)


def test_joint_training_predicts_time_better_than_a_constant(trained):
    loaded, test = trained
    assert loaded.ttlc_edges == tuple(bin_edges(3.0).tolist())
    p, mean, spread = Predictor(loaded).predict_with_ttlc(test.windows())
    np.testing.assert_array_equal(p, Predictor(loaded).predict(test.windows()))
    assert np.all(np.isfinite(mean)) and np.all((mean >= 0) & (mean <= 3)) and (spread >= 0).all()
    errors = ttlc_errors(mean, test.time_to_lane_change, test.label, spread)
    true = test.time_to_lane_change[test.label != LANE_KEEP]
    constant = float(np.sqrt(np.mean((true - true.mean()) ** 2)))  # best constant, in sample
    assert errors['count'] == true.size > 100
    assert errors['rmse'] < 0.85 * constant


def test_checkpoint_round_trip_keeps_the_head(tmp_path, trained):
    loaded, test = trained
    path = tmp_path / 'ttlc.pt'
    save_checkpoint(path, loaded)
    again = load_checkpoint(path, layout_features('P_C'))
    x = test.windows(slice(0, 50))
    for a, b in zip(Predictor(again).predict_with_ttlc(x), Predictor(loaded).predict_with_ttlc(x)):
        np.testing.assert_array_equal(a, b)


def test_checkpoint_without_head_loads_and_says_so(tmp_path):
    set_deterministic(0)
    names = layout_features('P_B')
    n = len(names)
    plain = LoadedModel(LaneChangeLSTM(n, 8).eval(), Normalisation(np.zeros(n), np.ones(n)),
                        names, 'P_B', 3.0, 30, {}, {})
    path = tmp_path / 'plain.pt'
    save_checkpoint(path, plain)
    payload = torch.load(path, weights_only=True)
    payload['version'] = 1  # what the shipped checkpoints of version 1 hold
    torch.save(payload, path)
    path.with_suffix('.npz').unlink()  # version 1 shipped no numpy export (it is now stale)
    old = Predictor.from_checkpoint(path)
    assert not old.has_ttlc and old.loaded.ttlc_edges is None
    x = np.random.default_rng(0).normal(size=(3, 30, n))
    np.testing.assert_array_equal(old.predict(x), Predictor(plain).predict(x))
    with pytest.raises(ModelError, match='no time-to-lane-change head'):
        old.predict_with_ttlc(x)
    with pytest.raises(ModelError):  # edges that do not fit the head
        save_checkpoint(tmp_path / 'bad.pt', LoadedModel(
            plain.model, plain.normalisation, names, 'P_B', 3.0, 30, {}, {}, (0.0, 1.0, 2.0)))


def test_fine_tuning_starts_from_the_initial_weights(trained):
    loaded, test = trained
    data = test  # any windows of the layout: a learning rate of 0 must keep the weights
    tuned, _ = train_model(data, 'P_C', TrainConfig(epochs=1, learning_rate=0.0,
                                                    weight_decay=0.0, lateral_bias_m=0.0,
                                                    lateral_wobble_m=0.0,
                                                    lateral_speed_noise_mps=0.0),
                           progress=False, initial=loaded)
    np.testing.assert_array_equal(tuned.normalisation.mean, loaded.normalisation.mean)
    x = test.windows(slice(0, 40))
    np.testing.assert_allclose(Predictor(tuned).predict_with_ttlc(x)[1],
                               Predictor(loaded).predict_with_ttlc(x)[1], atol=1e-6)
    assert tuned.training['initial']['layout'] == 'P_C'
