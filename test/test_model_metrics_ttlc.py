"""Tests of the per-time-to-lane-change AUC against hand-computed values."""

from lc_predictor.model.metrics import auc_by_time_to_lane_change
import numpy as np


def test_auc_per_bin_against_lane_keep_windows():
    # LK windows score 0.1, 0.3, 0.5; changes at 0.5 s score 0.9 (above every LK), at 1.5 s
    # 0.2 (above one of three LK), none in (2, 3]
    p = np.array([0.1, 0.3, 0.5, 0.9, 0.2])
    ttlc = np.array([-1, -1, -1, 0.5, 1.5])
    y = np.array([2, 2, 2, 0, 1])
    bins = auc_by_time_to_lane_change(p, ttlc, y)
    assert [b['count'] for b in bins] == [1, 1, 0]
    assert bins[0]['auc'] == 1.0
    assert abs(bins[1]['auc'] - 1.0 / 3.0) < 1e-12
    assert np.isnan(bins[2]['auc'])


def test_auc_ties_count_half_and_edges_are_right_closed():
    p = np.array([0.4, 0.4, 0.4])
    ttlc = np.array([-1, 1.0, 2.0])
    y = np.array([2, 0, 0])
    bins = auc_by_time_to_lane_change(p, ttlc, y)
    assert [b['count'] for b in bins] == [1, 1, 0]
    assert bins[0]['auc'] == 0.5 and bins[1]['auc'] == 0.5
