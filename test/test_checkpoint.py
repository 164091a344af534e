"""Tests of checkpoint round trips and refusals."""

import json

from lc_predictor.model.checkpoint import load_checkpoint, LoadedModel, ModelError
from lc_predictor.model.checkpoint import save_checkpoint
from lc_predictor.model.features import layout_features, Normalisation
from lc_predictor.model.inference import Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
import numpy as np
import pytest
import torch


def _loaded(layout='P_A'):
    set_deterministic(0)
    names = layout_features(layout)
    n = len(names)
    norm = Normalisation(np.arange(n, dtype=np.float32), np.full(n, 3.0, np.float32))
    return LoadedModel(LaneChangeLSTM(n).eval(), norm, names, layout, 2.5, 30,
                       {'data': {'source': 'unit test'}}, {'macro_f1': 0.5})


def test_round_trip_gives_identical_predictions(tmp_path):
    original = _loaded()
    path = tmp_path / 'model.pt'
    json_path = save_checkpoint(path, original)
    assert path.stat().st_size < 5e6
    payload = torch.load(path, weights_only=True)  # plain dict, no code state needed
    assert payload['feature_names'] == list(layout_features('P_A'))
    described = json.loads(json_path.read_text())
    assert described['horizon_s'] == 2.5 and described['metrics'] == {'macro_f1': 0.5}
    loaded = load_checkpoint(path, layout_features('P_A'))
    assert loaded.layout == 'P_A' and loaded.horizon_s == 2.5 and loaded.steps == 30
    assert loaded.training == {'data': {'source': 'unit test'}}
    np.testing.assert_array_equal(loaded.normalisation.mean, original.normalisation.mean)
    x = np.random.default_rng(0).normal(size=(4, 30, 25))
    np.testing.assert_array_equal(Predictor(loaded).predict(x), Predictor(original).predict(x))


def test_other_layout_is_refused(tmp_path):
    path = tmp_path / 'model.pt'
    save_checkpoint(path, _loaded('P_A'))
    with pytest.raises(ModelError, match='P_A'):
        load_checkpoint(path, layout_features('P_C'))
    with pytest.raises(ModelError, match='different order'):
        load_checkpoint(path, tuple(reversed(layout_features('P_A'))))
    with pytest.raises(ModelError):
        Predictor.from_checkpoint(path, layout_features('P_B'))
    with pytest.raises(ModelError):
        Predictor(load_checkpoint(path)).predict(np.zeros((1, 30, 21)))


def test_not_a_checkpoint_is_refused(tmp_path):
    path = tmp_path / 'other.pt'
    torch.save({'format': 'something else'}, path)
    with pytest.raises(ModelError):
        load_checkpoint(path)
    bad = tmp_path / 'garbage.pt'
    bad.write_bytes(b'not a zip')
    with pytest.raises(ModelError):
        load_checkpoint(bad)
