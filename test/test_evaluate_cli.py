"""Tests of the ``evaluate`` command: figures by hand, the bundled bag, input modes, bad input."""

import csv
import json
from pathlib import Path

from lc_predictor.evaluation_cli import load_sources, main, score_predictions
from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.model.dataset import WindowDataset
import numpy as np
import pytest

BAG = Path(__file__).resolve().parents[1] / 'bags' / 'sumo_i80_demo'


def hand_made_rows():
    """Two vehicles: one keeps its lane 20 frames, one changes left after 10 frames of LCL."""
    label = np.array([LANE_KEEP] * 20 + [LANE_CHANGE_LEFT] * 10)
    ttc = np.concatenate((np.full(20, -1.0), np.arange(10, 0, -1) * 0.1 - 0.05))
    n = label.size
    return WindowDataset(
        features=np.zeros((n, 1), np.float32), feature_names=('x',),
        window_rows=np.arange(n)[:, None], label=label, time_to_lane_change=ttc,
        vehicle_id=np.array([1] * 20 + [2] * 10), end_frame=np.concatenate(
            (np.arange(20), np.arange(10))), row_lateral_offset=np.zeros(n), row_vd=np.zeros(n),
        row_left_lane_exists=np.ones(n, bool), row_right_lane_exists=np.ones(n, bool))


def test_figures_by_hand():
    """Alarm onsets per hour, recall by time, ECE and TTC error match a hand count."""
    data = hand_made_rows()
    predicted = np.full(30, LANE_KEEP)
    predicted[[3, 4, 10]] = LANE_CHANGE_RIGHT  # two alarm onsets while keeping the lane
    predicted[20:] = [LANE_KEEP] * 3 + [LANE_CHANGE_LEFT] * 7  # caught 0.65 s before
    p = np.zeros((30, 3))
    p[np.arange(30), predicted] = 1.0
    s = score_predictions(data, p, predicted, predicted_ttc=data.time_to_lane_change + 0.2,
                          bootstrap=0)
    assert s['false_alarms']['onsets'] == 2
    assert s['false_alarms']['per_vehicle_hour'] == pytest.approx(2 / (20 * 0.1 / 3600))
    first = s['recall_by_time_to_change'][0]
    assert first['count'] == 10 and first['recall'] == pytest.approx(0.7)
    assert s['recall_by_time_to_change'][1]['count'] == 0
    # P(change) is 0 or 1: ECE = share of rows where it is wrong = (3 + 3) / 30
    assert s['ece_change']['value'] == pytest.approx(6 / 30)
    assert s['time_to_change_rmse_s']['value'] == pytest.approx(0.2)
    assert s['classes']['LCR']['f1']['value'] == 0.0


def test_vehicle_bootstrap_intervals_cover_the_value():
    """Intervals resample whole vehicles and hold the point estimate."""
    rng = np.random.default_rng(0)
    n = 400
    label = rng.choice([LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP], n, p=[0.2, 0.2, 0.6])
    p = rng.dirichlet(np.ones(3), n)
    p[np.arange(n), label] += 0.5
    p /= p.sum(axis=1, keepdims=True)
    data = WindowDataset(
        features=np.zeros((n, 1), np.float32), feature_names=('x',),
        window_rows=np.arange(n)[:, None], label=label,
        time_to_lane_change=np.where(label == LANE_KEEP, -1.0, rng.uniform(0.1, 3.0, n)),
        vehicle_id=np.repeat(np.arange(40), 10), end_frame=np.tile(np.arange(10), 40),
        row_lateral_offset=np.zeros(n), row_vd=np.zeros(n),
        row_left_lane_exists=np.ones(n, bool), row_right_lane_exists=np.ones(n, bool))
    s = score_predictions(data, p, p.argmax(axis=1), bootstrap=30)
    for entry in (s['macro_f1'], s['classes']['LCL']['auc'], s['ece_change']):
        low, high = entry['ci95']
        assert low <= entry['value'] <= high and high - low > 0.0
    low, high = s['false_alarms']['ci95']
    assert low <= s['false_alarms']['per_vehicle_hour'] <= high


@pytest.fixture(scope='module')
def sensing_model(tmp_path_factory) -> Path:
    """Write a tiny untrained P_B checkpoint with a TTLC head (no estimator run: fast)."""
    from lc_predictor.model.checkpoint import LoadedModel, save_checkpoint
    from lc_predictor.model.features import layout_features, Normalisation
    from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
    set_deterministic(0)
    names = layout_features('P_B')
    loaded = LoadedModel(LaneChangeLSTM(len(names), hidden_size=8, ttlc_bins=6).eval(),
                         Normalisation(np.zeros(len(names), np.float32),
                                       np.ones(len(names), np.float32)),
                         names, 'P_B', 3.0, 30, {}, {},
                         ttlc_edges=tuple(np.arange(7) * 0.5))
    path = tmp_path_factory.mktemp('model') / 'sensing.pt'
    save_checkpoint(path, loaded)
    return path


def test_bundled_bag_report_csv_and_rule(tmp_path, capsys, sensing_model):
    """The bag with ground truth gives a report, a JSON and one CSV row per scored frame."""
    out = tmp_path / 'eval'
    assert main([str(BAG), '--model', str(sensing_model), '--out', str(out),
                 '--bootstrap', '5']) == 0
    results = json.loads((out / 'report.json').read_text())
    assert results['input_mode'] == 'tracker'
    model, rule = results['predictors']['model'], results['predictors']['lateral rule']
    assert model['rows'] == rule['rows'] > 10000
    assert sum(model['support']) == model['rows']
    # the rule on causal lateral speed catches most changes in their last second
    assert rule['recall_by_time_to_change'][0]['recall'] > 0.8
    assert rule['macro_f1']['value'] > 0.5
    with open(out / 'predictions.csv') as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == model['rows']
    p = np.array([[float(r['p_lcl']), float(r['p_lcr']), float(r['p_lk'])] for r in rows])
    np.testing.assert_allclose(p.sum(axis=1), 1.0, atol=1e-4)
    changes = [r for r in rows if r['label'] != 'LK']
    assert changes and all(0 < float(r['time_to_change_s']) <= 3.0 for r in changes)
    assert all(r['time_to_change_s'] == '' for r in rows if r['label'] == 'LK')
    predicted = np.array([float(r['predicted_time_to_change_s']) for r in rows])
    assert ((predicted > 0) & (predicted < 3)).all()
    assert model['time_to_change_rmse_s']['count'] == len(changes)
    assert 'time_to_change_rmse_s' not in rule
    assert 'lateral rule' in capsys.readouterr().out


def test_tracker_mode_ignores_the_bags_lateral_speed():
    """Tracker mode re-estimates lateral speed causally; as-recorded keeps the bag's."""
    tracker = load_sources(BAG, 'tracker')[0].trajectories
    recorded = load_sources(BAG, 'as-recorded')[0].trajectories
    np.testing.assert_array_equal(tracker.d, recorded.d)
    assert np.abs(tracker.vd - recorded.vd).max() > 0.1
    moving = np.abs(recorded.vd) > 0.3
    assert np.corrcoef(tracker.vd[moving], recorded.vd[moving])[0, 1] > 0.8


def test_bad_input_exits_1_with_one_line(tmp_path, capsys):
    """A missing path, an unknown file kind or a broken model: exit 1 and one line."""
    assert main([str(tmp_path / 'absent.txt'), '--out', str(tmp_path / 'a')]) == 1
    assert 'no such file' in capsys.readouterr().err
    odd = tmp_path / 'data.json'
    odd.write_text('{}')
    assert main([str(odd), '--out', str(tmp_path / 'b')]) == 1
    assert 'not an NGSIM' in capsys.readouterr().err
    model = tmp_path / 'broken.pt'
    model.write_bytes(b'not a checkpoint')
    assert main([str(BAG), '--model', str(model), '--out', str(tmp_path / 'c'),
                 '--bootstrap', '0']) == 1
    err = capsys.readouterr().err
    assert 'cannot load the model' in err and err.count('\n') == 1
