"""A tiny end-to-end run on real simulator output: SUMO -> NGSIM loader -> dataset -> LSTM."""

from lc_predictor.maneuvers import NUM_CLASSES
from lc_predictor.model import metrics
from lc_predictor.model.dataset import split_vehicles
from lc_predictor.model.evaluate import predict_dataset
from lc_predictor.model.inference import Predictor
from lc_predictor.model.sources import dataset_from_sumo
from lc_predictor.model.train import train_model, TrainConfig
import numpy as np
import pytest

pytestmark = pytest.mark.slow


def test_small_sumo_run_trains_well_above_chance(tmp_path, monkeypatch):
    monkeypatch.setenv('LC_PREDICTOR_CACHE', str(tmp_path / 'cache'))
    data = dataset_from_sumo(3.0, 5, 'P_C', progress=False)
    train, test = split_vehicles(data.vehicle_id, 0.75, seed=0)
    assert not set(data.vehicle_id[train]) & set(data.vehicle_id[test])
    loaded, _ = train_model(data.select(train), 'P_C',
                            TrainConfig(epochs=6, hidden_size=32, patience=3,
                                        max_epoch_windows=3000), progress=False)
    test_data = data.select(test)
    p = predict_dataset(Predictor(loaded), test_data)
    y = test_data.label
    scores = metrics.classification_scores(y, p.argmax(axis=1))
    auc = [metrics.roc_auc(p[:, c], y == c) for c in range(NUM_CLASSES)]
    assert np.bincount(y, minlength=3).min() >= 20  # all three classes are in the test set
    assert scores['macro_f1'] > 0.55  # chance is about 0.33
    assert min(auc) > 0.75  # chance is 0.5
