"""Tests of padded (short-history) windows: indices, dataset round trips, batched prediction."""

from lc_predictor.model.baseline import baseline_probabilities
from lc_predictor.model.checkpoint import LoadedModel
from lc_predictor.model.dataset import build_windows, padded_windows, WindowDataset
from lc_predictor.model.evaluate import baseline_prediction, predict_dataset
from lc_predictor.model.features import layout_features, Normalisation
from lc_predictor.model.inference import pad_histories, Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.synthetic import synthetic_scene
import numpy as np
import pytest


def test_padded_windows_repeat_the_first_row_and_count_the_history():
    # vehicle 1: frames 0..4 (rows 0-4), a gap, then frame 7 (row 5); vehicle 2: frames 0..2
    vehicle = np.array([1, 1, 1, 1, 1, 1, 2, 2, 2])
    frame = np.array([0, 1, 2, 3, 4, 7, 0, 1, 2])
    rows, length = padded_windows(vehicle, frame, steps=4, min_steps=3)
    np.testing.assert_array_equal(rows, [[0, 0, 1, 2], [0, 1, 2, 3], [1, 2, 3, 4],
                                         [6, 6, 7, 8]])
    np.testing.assert_array_equal(length, [3, 4, 4, 3])
    rows, length = padded_windows(vehicle, frame, steps=4, min_steps=6)
    assert rows.shape == (0, 4) and length.shape == (0,)


def test_full_windows_are_the_padded_windows_of_full_length():
    scene = synthetic_scene(8, 50, seed=3)
    names = layout_features('P_A')
    full = build_windows(scene.nbh, scene.characteristics, scene.label,
                         scene.time_to_lane_change, names, lk_stride=1)
    padded = build_windows(scene.nbh, scene.characteristics, scene.label,
                           scene.time_to_lane_change, names, lk_stride=1, min_steps=10)
    assert full.history_length is None and (full.lengths() == 30).all()
    assert len(padded) > len(full)
    assert padded.lengths().min() == 10 and padded.lengths().max() == 30
    whole = padded.select(padded.lengths() == 30)
    np.testing.assert_array_equal(whole.window_rows, full.window_rows)
    np.testing.assert_array_equal(whole.label, full.label)


def test_history_length_survives_select_concatenate_and_save(tmp_path):
    scene = synthetic_scene(6, 45, seed=4)
    names = layout_features('P_B')
    padded = build_windows(scene.nbh, None, scene.label, scene.time_to_lane_change, names,
                           lk_stride=2, min_steps=10)
    full = build_windows(scene.nbh, None, scene.label, scene.time_to_lane_change, names,
                         lk_stride=2)
    both = WindowDataset.concatenate([padded, full])
    np.testing.assert_array_equal(both.lengths(),
                                  np.concatenate([padded.lengths(), full.lengths()]))
    padded.save(tmp_path / 'p.npz')
    again = WindowDataset.load(tmp_path / 'p.npz')
    np.testing.assert_array_equal(again.history_length, padded.history_length)
    full.save(tmp_path / 'f.npz')
    assert WindowDataset.load(tmp_path / 'f.npz').history_length is None
    picked = padded.select(np.arange(len(padded)) % 3 == 0)
    np.testing.assert_array_equal(picked.history_length, padded.history_length[::3])


@pytest.fixture
def tiny_predictor():
    set_deterministic(0)
    names = layout_features('P_B')
    norm = Normalisation(np.zeros(len(names), np.float32), np.ones(len(names), np.float32))
    model = LaneChangeLSTM(len(names), hidden_size=12).eval()
    return Predictor(LoadedModel(model, norm, names, 'P_B', 3.0, 30, {}, {}))


def test_predict_dataset_equals_the_node_on_each_history(tiny_predictor):
    scene = synthetic_scene(5, 40, seed=5)
    data = build_windows(scene.nbh, None, scene.label, scene.time_to_lane_change,
                         tiny_predictor.feature_names, lk_stride=1, min_steps=10)
    p = predict_dataset(tiny_predictor, data, batch=7)
    lengths = data.lengths()
    histories = [data.features[data.window_rows[i, 30 - lengths[i]:]] for i in range(len(data))]
    windows, length = pad_histories(histories, 30)
    np.testing.assert_array_equal(length, lengths)
    np.testing.assert_allclose(p, tiny_predictor.predict(windows, length), atol=1e-6)


def test_baseline_on_padded_windows_only_sees_the_real_history():
    scene = synthetic_scene(5, 40, seed=6)
    data = build_windows(scene.nbh, None, scene.label, scene.time_to_lane_change,
                         layout_features('P_B'), lk_stride=1, min_steps=10)
    predicted, p = baseline_prediction(data)
    rows, lengths = data.window_rows, data.lengths()
    assert lengths.min() < 30
    left, right = data.row_left_lane_exists, data.row_right_lane_exists
    for n in np.unique(lengths):
        # the rule applied to the real (unpadded) history alone
        which = lengths == n
        real = rows[which, 30 - n:]
        alone_predicted, alone = baseline_probabilities(
            data.row_lateral_offset[real], data.row_vd[real], left[real[:, -1]],
            right[real[:, -1]])
        np.testing.assert_allclose(p[which], alone, atol=1e-12)
        np.testing.assert_array_equal(predicted[which], alone_predicted)
    # the check can fail: rows before the real history (here zeros) would change the result
    short = lengths < 30
    zero_padded = np.where(np.arange(30)[None, :] < (30 - lengths)[:, None], 0.0,
                           data.row_vd[rows])
    _, p_zero = baseline_probabilities(data.row_lateral_offset[rows], zero_padded,
                                       left[rows[:, -1]], right[rows[:, -1]])
    assert np.abs(p_zero[short] - p[short]).max() > 1e-3
