"""Test of the evaluation report: its figures are those of the saved model on the test vehicles."""

import json

from lc_predictor.model.checkpoint import load_checkpoint
from lc_predictor.model.dataset import split_vehicles
from lc_predictor.model.evaluate import main
from lc_predictor.model.features import layout_features
from lc_predictor.model.inference import Predictor
from lc_predictor.model.train import synthetic_dataset
import numpy as np
import pytest
from sklearn.metrics import accuracy_score, f1_score, roc_auc_score


def test_evaluate_reports_the_saved_model_on_the_test_vehicles(tmp_path, capsys):
    out = tmp_path / 'report'
    assert main(['--synthetic', '40', '--layouts', 'P_B', '--seeds', '0', '--epochs', '2',
                 '--bootstrap', '20', '--lk-stride', '5', '--out', str(out)]) == 0
    results = json.loads((out / 'metrics.json').read_text())
    scores = results['layouts']['P_B'][0]
    # the same data and split, scored here with scikit-learn from the saved checkpoint
    data = synthetic_dataset(40, 'P_C', seed=0, lk_stride=5).project(layout_features('P_B'))
    train_mask, test_mask = split_vehicles(data.vehicle_id, 0.75, seed=0)
    test = data.select(test_mask)
    assert not set(test.vehicle_id) & set(data.select(train_mask).vehicle_id)
    p = Predictor(load_checkpoint(out / 'model_P_B.pt')).predict(test.windows())
    y, predicted = test.label, p.argmax(axis=1)
    assert scores['windows'] == len(y) == results['baseline']['windows']
    assert scores['vehicles'] == len(np.unique(test.vehicle_id))
    assert scores['support'] == np.bincount(y, minlength=3).tolist()
    assert scores['accuracy'] == pytest.approx(accuracy_score(y, predicted))
    assert scores['macro_f1'] == pytest.approx(
        f1_score(y, predicted, labels=[0, 1, 2], average='macro', zero_division=0))
    for c in range(3):
        assert scores['auc'][c] == pytest.approx(roc_auc_score(y == c, p[:, c]))
    report = (out / 'report.md').read_text()
    assert f'macro-F1 {scores["macro_f1"]:.3f}' in report
    assert 'Autoware-style rule baseline' in report and 'LSTM P_B' in report
    assert (out / 'P_B.png').stat().st_size > 0 and (out / 'baseline.png').exists()
    assert (out / 'model_P_B.pt').stat().st_size < 5e6
    assert 'Ablation' in capsys.readouterr().out
