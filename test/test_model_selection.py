"""Tests of recording folds, nested draws and of the common false-alarm operating point."""

from types import SimpleNamespace

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.model.selection import change_decision, recall_at_false_alarm_rate
from lc_predictor.model.selection import nested_subset, recording_folds, recording_of
from lc_predictor.model.sources import RECORDING_VEHICLE_ID_STRIDE
import numpy as np
import pytest


def test_folds_keep_each_recording_whole_and_use_every_fold():
    recording = np.repeat(np.arange(7), 5)
    vehicle = recording * RECORDING_VEHICLE_ID_STRIDE + np.tile(np.arange(5), 7)
    fold = recording_folds(vehicle, 3, seed=1)
    for r in range(7):
        assert len(set(fold[recording == r].tolist())) == 1
    per_fold = [len(set(recording[fold == k].tolist())) for k in range(3)]
    assert sorted(per_fold) == [2, 2, 3]
    assert np.array_equal(fold, recording_folds(vehicle, 3, seed=1))
    with pytest.raises(ValueError, match='cannot fill'):
        recording_folds(vehicle, 8)


def test_change_decision_picks_the_likelier_side_above_the_threshold():
    p = np.array([[0.5, 0.1, 0.4], [0.1, 0.3, 0.6], [0.2, 0.2, 0.6], [0.05, 0.05, 0.9]])
    assert change_decision(p, 0.5).tolist() == [LANE_CHANGE_LEFT, LANE_KEEP, LANE_KEEP,
                                                LANE_KEEP]
    assert change_decision(p, 0.4).tolist() == [LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT,
                                                LANE_CHANGE_LEFT, LANE_KEEP]


def _windows(p_change_lk, p_change_lc):
    """Two LK vehicles (one window each, stride 1) and change windows of a third vehicle."""
    n_lk, n_lc = len(p_change_lk), len(p_change_lc)
    p = np.zeros((n_lk + n_lc, 3))
    p[:, LANE_CHANGE_LEFT] = np.concatenate([p_change_lk, p_change_lc])
    p[:, LANE_KEEP] = 1.0 - p[:, LANE_CHANGE_LEFT]
    data = SimpleNamespace(
        label=np.array([LANE_KEEP] * n_lk + [LANE_CHANGE_LEFT] * n_lc),
        vehicle_id=np.array(list(range(n_lk)) + [99] * n_lc),
        end_frame=np.arange(n_lk + n_lc), lk_stride=1)
    return p, data


def test_recall_at_false_alarm_rate_moves_the_threshold_above_the_alarms():
    # 4 LK vehicles of one frame each: 4 frames = 4 / 36000 h; P(change) of them 0.2 .. 0.8
    p, data = _windows([0.2, 0.4, 0.6, 0.8], [0.3, 0.5, 0.7, 0.9])
    hour_per_window = 0.1 / 3600.0
    none = recall_at_false_alarm_rate(p, data, rate=0.0)
    assert none['fa_per_hour'] == 0.0 and 0.8 < none['threshold'] <= 0.9 + 1e-6
    assert none['recall'] == pytest.approx(0.25)  # only the 0.9 window is caught
    two = recall_at_false_alarm_rate(p, data, rate=2.0 / (4 * hour_per_window))
    assert 0.4 < two['threshold'] <= 0.6 + 1e-6 and two['recall'] == pytest.approx(0.75)
    everything = recall_at_false_alarm_rate(p, data, rate=1e9)
    assert everything['threshold'] == 0.0 and everything['recall'] == 1.0


def test_nested_subset_is_seeded_nested_and_keeps_whole_recordings():
    vehicle_id = np.repeat(np.arange(20) * RECORDING_VEHICLE_ID_STRIDE, 3) + np.tile([1, 2, 3], 20)
    recording = recording_of(vehicle_id)
    np.testing.assert_array_equal(recording, np.repeat(np.arange(20), 3))
    quarter = nested_subset(recording, 0.25, seed=4)
    half = nested_subset(recording, 0.5, seed=4)
    assert len(np.unique(recording[quarter])) == 5 and len(np.unique(recording[half])) == 10
    assert not (quarter & ~half).any()  # nested: the quarter's recordings are in the half
    assert all(quarter[recording == r].all() or not quarter[recording == r].any()
               for r in range(20))  # whole recordings, never part of one
    np.testing.assert_array_equal(quarter, nested_subset(recording, 0.25, seed=4))
    assert not np.array_equal(quarter, nested_subset(recording, 0.25, seed=5))
    assert nested_subset(recording, 1.0, seed=4).all()
    assert len(np.unique(recording[nested_subset(recording, 0.01, seed=4)])) == 1
    by_vehicle = nested_subset(vehicle_id, 0.5, seed=4)  # vehicles: recordings may be split
    assert len(np.unique(vehicle_id[by_vehicle])) == 30
    assert any(0 < by_vehicle[recording == r].sum() < 3 for r in range(20))
    with pytest.raises(ValueError):
        nested_subset(recording, 0.0, seed=4)
