"""FeatureHistory: continuity, restarts on gaps and stamps going backwards, bounded memory."""

from lc_predictor.model.online import continues_history, FeatureHistory
import numpy as np
import pytest


def test_windows_are_right_aligned_and_bounded():
    history = FeatureHistory(n_features=2, steps=3)
    for frame in range(5):
        history.push(frame, np.array([7]), np.array([[frame, -frame]]))
    windows, length = history.windows(np.array([7, 8]))
    assert length.tolist() == [3, 0]
    assert windows[0, :, 0].tolist() == [2, 3, 4]
    assert not windows[1].any()


def test_gap_and_backwards_stamp_restart_history():
    history = FeatureHistory(n_features=1, steps=4)
    for frame in (0, 1, 2):
        history.push(frame, np.array([1]), np.array([[frame]]))
    history.push(10, np.array([1]), np.array([[10]]))  # a jump forward
    assert history.history_length(np.array([1])).tolist() == [1]
    history.push(11, np.array([1]), np.array([[11]]))
    history.push(3, np.array([1]), np.array([[3]]))  # a bag that loops
    windows, length = history.windows(np.array([1]))
    assert length.tolist() == [1]
    assert windows[0, -1, 0] == 3
    assert history.restarts == 2


def test_duplicate_push_in_one_frame_keeps_first_and_stale_vehicles_drop():
    history = FeatureHistory(n_features=1, steps=2)
    history.push(0, np.array([1, 1, 2]), np.array([[5], [6], [7]]))
    windows, _ = history.windows(np.array([1]))
    assert windows[0, -1, 0] == 5
    assert sorted(history.drop_stale(20, max_age_frames=10)) == [1, 2]
    assert len(history) == 0


def test_invalid_arguments():
    with pytest.raises(ValueError):
        FeatureHistory(n_features=1, steps=0)


def test_default_rule_is_consecutive_frames_as_in_training():
    history = FeatureHistory(n_features=1, steps=4)
    for frame in (0, 1, 3, 4):  # one frame missing between 1 and 3
        history.push(frame, np.array([1]), np.array([[frame]]))
    assert history.history_length(np.array([1])).tolist() == [2]  # restarted at frame 3
    assert continues_history(np.array([4, 4, 4]), np.array([5, 6, 4])).tolist() == \
        [True, False, False]


def test_a_slot_freed_by_a_stale_vehicle_starts_a_new_vehicle_with_zero_padding():
    """Rows live in shared slots: a new vehicle must not see the rows of a forgotten one."""
    history = FeatureHistory(n_features=2, steps=3)
    for frame in range(3):
        history.push(frame, np.array([7]), np.full((1, 2), 5.0 + frame))
    assert history.drop_stale(10, 2) == [7]
    history.push(10, np.array([8, 8]), np.array([[1.0, 2.0], [9.0, 9.0]]))  # second copy ignored
    windows, length = history.windows(np.array([8, 7]))
    np.testing.assert_array_equal(windows[0], [[0.0, 0.0], [0.0, 0.0], [1.0, 2.0]])
    np.testing.assert_array_equal(windows[1], np.zeros((3, 2)))
    np.testing.assert_array_equal(length, [1, 0])
    np.testing.assert_array_equal(history.last_frames(np.array([8, 7])), [10, -1])
    assert len(history) == 1 and history.restarts == 0
