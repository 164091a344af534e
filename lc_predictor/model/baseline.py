"""
Rule baseline in the manner of Autoware's map_based_prediction ``time_to_change_lane`` check.

Autoware low-pass filters an object's lateral velocity (cutoff 0.1 Hz), computes the distance
from the object's centre to its lane's left and right boundaries and the time to reach each one
at that velocity, and predicts a lane change towards a side when the distance is below
``dist_threshold_for_lane_change_detection`` (1.0 m) and the time below
``time_threshold_for_lane_change_detection`` (5.0 s); the defaults here are those values.
Here the lane is the target's lane of width ``lane_width_m``; with the lateral offset ``o``
from the lane centre (+ right) the distances are ``w/2 + o`` (left) and ``w/2 - o`` (right).
No change is predicted towards a side without a lane. The filter is a first-order low-pass
run over the window's lateral speeds, from its first step.

For ROC curves and the Brier score the rule also gives a soft score per side,
``u = min(1, d_thr / d) * min(1, t_thr / t)`` (1 exactly when the rule fires, 0 when moving
away or without a lane), turned into probabilities ``[u_left, u_right, 1 - u_left - u_right]``
(at most one side can be approached at a time, so they sum to 1).
"""

from __future__ import annotations

from dataclasses import dataclass

from lc_predictor.maneuvers import LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT, LANE_KEEP
from lc_predictor.traffic.trajectories import FRAME_PERIOD_S, LANE_WIDTH_M
import numpy as np


@dataclass
class BaselineParams:
    """Thresholds of the rule (Autoware's defaults)."""

    dist_threshold_m: float = 1.0
    time_threshold_s: float = 5.0
    cutoff_hz: float = 0.1
    lane_width_m: float = LANE_WIDTH_M


def low_pass(x: np.ndarray, cutoff_hz: float, dt: float = FRAME_PERIOD_S) -> np.ndarray:
    """Return the first-order low-pass of each row of (N, T) samples, started at sample 0."""
    x = np.asarray(x, dtype=np.float64)
    alpha = dt / (dt + 1.0 / (2.0 * np.pi * cutoff_hz))
    y = np.empty_like(x)
    y[:, 0] = x[:, 0]
    for t in range(1, x.shape[1]):
        y[:, t] = y[:, t - 1] + alpha * (x[:, t] - y[:, t - 1])
    return y


def _side_score(distance: np.ndarray, speed_towards: np.ndarray, exists: np.ndarray,
                params: BaselineParams) -> np.ndarray:
    """Return the soft score u of one side (1 when the rule fires)."""
    distance = np.maximum(distance, 1e-6)
    with np.errstate(divide='ignore'):
        time_to_bound = np.where(speed_towards > 0, distance / speed_towards, np.inf)
    u = (np.minimum(1.0, params.dist_threshold_m / distance)
         * np.minimum(1.0, params.time_threshold_s / time_to_bound))
    return np.where(exists & (speed_towards > 0), u, 0.0)


def baseline_probabilities(lateral_offset: np.ndarray, lateral_speed: np.ndarray,
                           left_lane_exists: np.ndarray, right_lane_exists: np.ndarray,
                           params: BaselineParams | None = None
                           ) -> tuple[np.ndarray, np.ndarray]:
    """
    Apply the rule to windows of the target's lateral state.

    :param lateral_offset: (N, T) offset from the lane centre, + right (m); the last column is
        the current step.
    :param lateral_speed: (N, T) lateral speed, + right (m/s).
    :param left_lane_exists: (N,) whether a lane exists to the left.
    :param right_lane_exists: (N,) whether a lane exists to the right.
    :param params: thresholds.
    :return: predicted classes (N,) of the rule and probabilities (N, 3) of the soft score.
    """
    params = params or BaselineParams()
    offset = np.asarray(lateral_offset, dtype=np.float64)[:, -1]
    speed = low_pass(np.asarray(lateral_speed, dtype=np.float64), params.cutoff_hz)[:, -1]
    half = params.lane_width_m / 2.0
    u_left = _side_score(half + offset, -speed, np.asarray(left_lane_exists, dtype=bool), params)
    u_right = _side_score(half - offset, speed, np.asarray(right_lane_exists, dtype=bool),
                          params)
    probabilities = np.stack([u_left, u_right, 1.0 - u_left - u_right], axis=1)
    predicted = np.full(len(offset), LANE_KEEP, dtype=np.int64)
    predicted[u_left >= 1.0] = LANE_CHANGE_LEFT
    predicted[u_right >= 1.0] = LANE_CHANGE_RIGHT
    return predicted, probabilities
