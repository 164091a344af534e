"""Tests of the window dataset: contiguity, labels, shapes, split, weights, cache."""

from lc_predictor.maneuvers import LANE_KEEP, UNDEFINED
from lc_predictor.model.dataset import build_windows, cached_dataset, class_weights
from lc_predictor.model.dataset import contiguous_windows, split_vehicles, WindowDataset
from lc_predictor.model.features import layout_features
from lc_predictor.model.synthetic import synthetic_scene
import numpy as np
import pytest


def test_contiguous_windows_skip_gaps_and_other_vehicles():
    vehicle = np.array([1, 1, 1, 1, 1, 2, 2, 2, 1])
    frame = np.array([0, 1, 2, 4, 5, 0, 1, 2, 6])
    rows = contiguous_windows(vehicle, frame, 3)
    # vehicle 1: frames 0-2 and 4-6 (gap at 3); vehicle 2: frames 0-2
    np.testing.assert_array_equal(rows, [[0, 1, 2], [3, 4, 8], [5, 6, 7]])
    assert contiguous_windows(vehicle, frame, 4).shape == (0, 4)


def test_build_windows_shapes_labels_and_stride():
    scene = synthetic_scene(20, 80, seed=1)
    data = build_windows(scene.nbh, scene.characteristics, scene.label,
                         scene.time_to_lane_change, layout_features('P_A'), lk_stride=5)
    assert data.windows().shape == (len(data), 30, 25)
    end = data.end_rows()
    np.testing.assert_array_equal(data.label, scene.label[end])
    np.testing.assert_array_equal(data.vehicle_id, scene.nbh.ids[end, 0])
    assert not (data.label == UNDEFINED).any()
    assert (data.end_frame[data.label == LANE_KEEP] % 5 == 0).all()
    # every window is 30 consecutive frames of its vehicle
    frames = scene.nbh.frame[data.window_rows]
    assert (np.diff(frames, axis=1) == 1).all()
    assert (scene.nbh.ids[data.window_rows, 0] == data.vehicle_id[:, None]).all()
    lc = data.label != LANE_KEEP
    assert ((data.time_to_lane_change[lc] > 0) & (data.time_to_lane_change[lc] <= 3.0)).all()


def test_split_by_vehicle_is_disjoint_seeded_and_75_25():
    vehicle = np.repeat(np.arange(40), 7)
    first, second = split_vehicles(vehicle, 0.75, seed=4)
    assert not set(vehicle[first]) & set(vehicle[second])
    assert (first ^ second).all()
    assert len(set(vehicle[first])) == 30
    again, _ = split_vehicles(vehicle, 0.75, seed=4)
    np.testing.assert_array_equal(first, again)
    other, _ = split_vehicles(vehicle, 0.75, seed=5)
    assert not np.array_equal(first, other)


def test_class_weights_inverse_frequency():
    weights = class_weights(np.array([0, 1, 1, 2, 2, 2, 2, 2, 2, 2]))
    np.testing.assert_allclose(weights, [10 / 3, 10 / 6, 10 / 21], rtol=1e-6)
    np.testing.assert_allclose(class_weights(np.array([2, 2])), [0.0, 0.0, 1.0])


def test_save_load_cache_round_trip(tmp_path, monkeypatch):
    monkeypatch.setenv('LC_PREDICTOR_CACHE', str(tmp_path / 'cache'))
    scene = synthetic_scene(6, 60, seed=2)
    source = tmp_path / 'input.txt'
    source.write_text('abc')
    calls = []

    def build():
        calls.append(1)
        return build_windows(scene.nbh, scene.characteristics, scene.label,
                             scene.time_to_lane_change, layout_features('P_C'),
                             description={'source': 'test'})

    first = cached_dataset(source, {'layout': 'P_C'}, build)
    second = cached_dataset(source, {'layout': 'P_C'}, build)
    assert len(calls) == 1
    assert second.feature_names == first.feature_names and second.description == first.description
    np.testing.assert_array_equal(second.windows(), first.windows())
    np.testing.assert_array_equal(second.label, first.label)
    cached_dataset(source, {'layout': 'P_C', 'horizon_s': 2.0}, build)
    source.write_text('abd')
    cached_dataset(source, {'layout': 'P_C'}, build)
    assert len(calls) == 3


def test_concatenate_offsets_rows():
    a = synthetic_scene(3, 50, seed=1)
    parts = [build_windows(s.nbh, s.characteristics, s.label, s.time_to_lane_change,
                           layout_features('P_B')) for s in (a, a)]
    both = WindowDataset.concatenate(parts)
    assert len(both) == 2 * len(parts[0])
    np.testing.assert_array_equal(both.windows()[len(parts[0]):], parts[1].windows())
    with pytest.raises(ValueError):
        WindowDataset.concatenate([parts[0], build_windows(
            a.nbh, a.characteristics, a.label, a.time_to_lane_change, layout_features('P_A'))])


def test_project_selects_columns_by_name():
    scene = synthetic_scene(4, 50, seed=3)
    wide = build_windows(scene.nbh, scene.characteristics, scene.label,
                         scene.time_to_lane_change, layout_features('P_C'))
    narrow = build_windows(scene.nbh, scene.characteristics, scene.label,
                           scene.time_to_lane_change, layout_features('P_B'))
    projected = wide.project(layout_features('P_B'))
    assert projected.feature_names == narrow.feature_names
    np.testing.assert_array_equal(projected.windows(), narrow.windows())
    with pytest.raises(ValueError):
        narrow.project(layout_features('P_A'))
