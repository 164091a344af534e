"""Tests of the Autoware-style time-to-boundary rule."""

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.model.baseline import baseline_probabilities, BaselineParams, low_pass
import numpy as np
import pytest


def _constant(values, steps=30):
    return np.repeat(np.asarray(values, dtype=np.float64)[:, None], steps, axis=1)


def test_rule_hand_computed():
    params = BaselineParams(dist_threshold_m=1.0, time_threshold_s=5.0, lane_width_m=3.6)
    # offsets from the lane centre (+ right) and constant lateral speeds (+ right)
    offset = _constant([-1.0, -1.0, 1.2, 0.0, -1.0, -1.0])
    speed = _constant([-0.3, -0.1, 0.5, -0.5, 0.3, -0.3])
    left = np.array([True, True, True, True, True, False])
    right = np.array([True, True, True, True, True, True])
    predicted, p = baseline_probabilities(offset, speed, left, right, params)
    # 0: 0.8 m to the left boundary at 0.3 m/s = 2.7 s: fires
    # 1: 0.8 m at 0.1 m/s = 8 s: u = 1 * 5 / 8
    # 2: 0.6 m to the right boundary at 0.5 m/s: fires
    # 3: 1.8 m to the left boundary at 0.5 m/s = 3.6 s: u = 1 / 1.8
    # 4: moving away from the near boundary: 2.8 m at 0.3 m/s to the right = 9.33 s
    # 5: no left lane
    assert predicted.tolist() == [LANE_CHANGE_LEFT, LANE_KEEP, LANE_CHANGE_RIGHT, LANE_KEEP,
                                  LANE_KEEP, LANE_KEEP]
    np.testing.assert_allclose(p[:, 0], [1.0, 5 / 8, 0.0, 1 / 1.8, 0.0, 0.0])
    np.testing.assert_allclose(p[:, 1], [0.0, 0.0, 1.0, 0.0, (1 / 2.8) * (5 / (2.8 / 0.3)), 0.0])
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert (p >= 0).all()


def test_low_pass_step_response():
    x = np.ones((1, 11))
    x[0, 0] = 0.0
    y = low_pass(x, cutoff_hz=1.0, dt=0.1)
    alpha = 0.1 / (0.1 + 1 / (2 * np.pi))
    assert y[0, 0] == 0.0
    assert y[0, 10] == pytest.approx(1 - (1 - alpha) ** 10)
    np.testing.assert_allclose(low_pass(np.full((2, 5), 3.0), 0.1), 3.0)
