"""Tests of the metrics (scikit-learn wrappers and our own) against hand-computed values."""

import warnings

from lc_predictor.model.metrics import auc, bootstrap_interval, brier_score
from lc_predictor.model.metrics import classification_scores, confusion_matrix
from lc_predictor.model.metrics import false_alarm_rate, recall_by_time_to_lane_change
from lc_predictor.model.metrics import reliability, roc_auc, roc_curve
import numpy as np
import pytest


def test_confusion_and_scores_hand_computed():
    y_true = np.array([0, 0, 0, 1, 1, 2, 2, 2, 2, 2])
    y_pred = np.array([0, 0, 2, 1, 0, 2, 2, 2, 1, 2])
    cm = confusion_matrix(y_true, y_pred)
    np.testing.assert_array_equal(cm, [[2, 0, 1], [1, 1, 0], [0, 1, 4]])
    s = classification_scores(y_true, y_pred)
    assert s['accuracy'] == pytest.approx(0.7)
    np.testing.assert_allclose(s['precision'], [2 / 3, 1 / 2, 4 / 5])
    np.testing.assert_allclose(s['recall'], [2 / 3, 1 / 2, 4 / 5])
    np.testing.assert_allclose(s['f1'], [2 / 3, 1 / 2, 4 / 5])
    assert s['macro_f1'] == pytest.approx((2 / 3 + 1 / 2 + 4 / 5) / 3)
    empty = classification_scores(np.array([2, 2]), np.array([2, 2]))
    assert empty['f1'] == [0.0, 0.0, 1.0]


def test_roc_and_auc_hand_computed():
    fpr, tpr, thresholds = roc_curve(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1]))
    np.testing.assert_allclose(fpr, [0, 0, 0.5, 0.5, 1])
    np.testing.assert_allclose(tpr, [0, 0.5, 0.5, 1, 1])
    np.testing.assert_allclose(thresholds, [np.inf, 0.8, 0.4, 0.35, 0.1])
    assert auc(fpr, tpr) == pytest.approx(0.75)
    # ties count one half: P(pos > neg) with one tie out of four pairs
    assert roc_auc(np.array([0.5, 0.5, 0.9, 0.1]), np.array([1, 0, 1, 0])) == pytest.approx(
        (1 + 1 + 1 + 0.5) / 4)
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        assert np.isnan(roc_auc(np.array([0.1, 0.2]), np.array([1, 1])))
    # every distinct score is a point, collinear ones included (the plots and AUC bins use them)
    fpr, tpr, _ = roc_curve(np.array([0.9, 0.8, 0.7, 0.1]), np.array([1, 1, 1, 0]))
    np.testing.assert_allclose(tpr, [0, 1 / 3, 2 / 3, 1, 1])
    np.testing.assert_allclose(fpr, [0, 0, 0, 0, 1])


def test_auc_equals_mann_whitney_on_random_scores():
    rng = np.random.default_rng(0)
    score = np.round(rng.random(300), 2)
    positive = rng.random(300) < 0.3
    pos, neg = score[positive], score[~positive]
    mw = np.mean((pos[:, None] > neg[None]) + 0.5 * (pos[:, None] == neg[None]))
    assert roc_auc(score, positive) == pytest.approx(mw)


def test_brier_and_reliability_hand_computed():
    p = np.array([[1.0, 0.0, 0.0], [0.5, 0.5, 0.0]])
    assert brier_score(p, np.array([0, 2])) == pytest.approx((0 + 0.25 + 0.25 + 1) / 2)
    r = reliability(np.array([0.05, 0.15, 0.95, 0.92]), np.array([0, 1, 1, 1]), bins=10)
    assert r['count'][0] == 1 and r['count'][1] == 1 and r['count'][9] == 2
    assert r['observed'][9] == 1.0 and r['mean_predicted'][9] == pytest.approx(0.935)
    assert np.isnan(r['observed'][5])
    assert r['ece'] == pytest.approx((0.05 + 0.85 + 2 * 0.065) / 4)


def test_absent_class_keeps_its_row_and_bins_are_right_closed():
    # class 1 is never true: its confusion row is zeros, the Brier score still has 3 columns
    cm = confusion_matrix(np.array([0, 2]), np.array([0, 2]))
    np.testing.assert_array_equal(cm, [[1, 0, 0], [0, 0, 0], [0, 0, 1]])
    p = np.array([[0.2, 0.8, 0.0], [0.0, 0.0, 1.0]])
    assert brier_score(p, np.array([0, 2])) == pytest.approx((0.64 + 0.64 + 0) / 2)
    # 1 - u - 0 style rounding below 0 is clipped, a real excursion refused
    p_rounded = np.array([[1.0, 1e-17, -1e-17], [0.0, 0.0, 1.0]])
    assert brier_score(p_rounded, np.array([0, 2])) == pytest.approx(0.0)
    with pytest.raises(ValueError, match='within'):
        brier_score(np.array([[1.5, -0.5, 0.0]]), np.array([0]))
    # 0 and 0.1 fall into the first bin (0, 0.1], 0.1000001 into the second, 1 into the last
    r = reliability(np.array([0.0, 0.1, 0.1000001, 1.0]), np.array([0, 1, 0, 1]), bins=10)
    assert r['count'] == [2, 1, 0, 0, 0, 0, 0, 0, 0, 1]
    assert r['observed'][0] == 0.5 and r['mean_predicted'][0] == pytest.approx(0.05)
    rounded = reliability(np.array([-1e-16, 1.0 + 1e-16]), np.array([0, 1]), bins=10)
    assert rounded['count'] == [1] + [0] * 8 + [1] and rounded['ece'] == 0.0
    with pytest.raises(ValueError, match='within'):
        reliability(np.array([0.5, 1.2]), np.array([0, 1]))
    empty = reliability(np.array([]), np.array([], dtype=bool))
    assert empty['count'] == [0] * 10 and empty['ece'] == 0.0
    fpr, tpr, _ = roc_curve(np.array([0.1, 0.2]), np.array([1, 1]))
    assert np.isnan(fpr).all() and tpr[-1] == 1.0


def test_bootstrap_interval_by_cluster():
    value = np.array([1.0, 1.0, 3.0, 3.0])
    cluster = np.array([7, 7, 8, 8])
    low, high = bootstrap_interval(lambda idx: value[idx].mean(), cluster, n_resamples=400)
    assert 1.0 <= low < 2.0 < high <= 3.0
    constant = bootstrap_interval(lambda idx: 5.0, cluster)
    assert constant == (5.0, 5.0)


def test_false_alarm_rate_counts_onsets():
    vehicle = np.array([1, 1, 1, 1, 2, 2, 3])
    frame = np.array([0, 10, 20, 30, 0, 10, 0])
    y_true = np.array([2, 2, 2, 2, 2, 2, 0])
    y_pred = np.array([0, 1, 2, 0, 2, 2, 0])
    out = false_alarm_rate(vehicle, frame, y_true, y_pred, stride_frames=10, frame_period_s=0.1)
    # vehicle 1: alarms at 0 and 10 are one episode, at 30 a second one; vehicle 3 is not LK
    assert out['alarms'] == 2
    assert out['lk_hours'] == pytest.approx(6 * 1.0 / 3600)
    assert out['per_hour'] == pytest.approx(2 / (6 / 3600))


def test_false_alarm_episode_ends_at_a_new_vehicle_or_a_gap():
    # vehicle 1 ends in an alarm and vehicle 2 starts with one: two onsets; vehicle 2's alarms at
    # 0 and 50 are more than one stride apart: a third onset
    vehicle = np.array([1, 1, 2, 2])
    frame = np.array([0, 10, 0, 50])
    out = false_alarm_rate(vehicle, frame, np.full(4, 2), np.array([2, 0, 1, 1]),
                           stride_frames=10, frame_period_s=0.1)
    assert out['alarms'] == 3


def test_recall_by_time_to_lane_change_bins():
    ttlc = np.array([0.5, 0.9, 1.5, 2.5, 2.8, -1.0])
    y_true = np.array([0, 1, 0, 1, 0, 2])
    y_pred = np.array([0, 2, 0, 1, 2, 2])
    bins = recall_by_time_to_lane_change(ttlc, y_true, y_pred)
    assert [b['count'] for b in bins] == [2, 1, 2]
    assert [b['recall'] for b in bins] == [0.5, 1.0, 0.5]
