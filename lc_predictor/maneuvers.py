"""
Manoeuvre classes, in the order of the model's outputs and of the message constants.

The values are those of ``LaneChangePrediction.msg`` and ``LaneChangeLabel.msg``; this module
is their Python side for code that does not import ROS (``test/test_prediction_msg.py`` checks
that both agree). Lanes are counted from the left, 1 = leftmost, as in the tracker input.
"""

from __future__ import annotations

import numpy as np

LANE_CHANGE_LEFT = 0  # LCL
LANE_CHANGE_RIGHT = 1  # LCR
LANE_KEEP = 2  # LK
UNDEFINED = 255  # a window that is neither LCL/LCR within the horizon nor a full horizon of LK

CLASS_NAMES = ('LCL', 'LCR', 'LK')
NUM_CLASSES = 3

LANE_NONE = 0  # target lane of a change towards a side without a lane
LANE_SHIFT = (-1, 1, 0)  # lane index change of LCL, LCR, LK (index 1 is the leftmost lane)


def target_lanes(current_lane: np.ndarray, maneuver: np.ndarray, left_lane_exists: np.ndarray,
                 right_lane_exists: np.ndarray) -> np.ndarray:
    """
    Return the lane each vehicle's manoeuvre leads into: the adjacent lane, or its own for LK.

    :param current_lane: (N,) lane index now (1 = leftmost).
    :param maneuver: (N,) LANE_CHANGE_LEFT, LANE_CHANGE_RIGHT or LANE_KEEP.
    :param left_lane_exists: (N,) whether a lane exists to the left.
    :param right_lane_exists: (N,) whether a lane exists to the right.
    :return: int64 (N,) lane index, LANE_NONE where the manoeuvre points at a missing lane.
    """
    lane = np.asarray(current_lane, dtype=np.int64).reshape(-1)
    maneuver = np.asarray(maneuver, dtype=np.int64).reshape(-1)
    if np.any((maneuver < 0) | (maneuver >= NUM_CLASSES)):
        raise ValueError(f'manoeuvres must be in 0..{NUM_CLASSES - 1}')
    exists = np.stack([np.asarray(left_lane_exists, dtype=bool).reshape(-1),
                       np.asarray(right_lane_exists, dtype=bool).reshape(-1),
                       np.ones(lane.shape, dtype=bool)], axis=1)
    rows = np.arange(lane.shape[0])
    target = lane + np.asarray(LANE_SHIFT, dtype=np.int64)[maneuver]
    return np.where(exists[rows, maneuver] & (target >= 1), target, LANE_NONE)
