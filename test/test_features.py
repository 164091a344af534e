"""Tests of the feature layouts and the normalisation."""

from lc_predictor.model.features import layout_features, LAYOUTS, Normalisation, row_features
from lc_predictor.model.synthetic import synthetic_scene
import numpy as np
import pytest


def _one_row_nbh():
    scene = synthetic_scene(1, 40, seed=3)
    nbh = scene.nbh
    row = 5
    nbh.present[row] = [True, True, False, True, False, False, False]
    nbh.s[row] = [100.0, 130.0, 0.0, 112.0, 0.0, 0.0, 0.0]
    nbh.v[row] = [20.0, 18.0, 0.0, 25.0, 0.0, 0.0, 0.0]
    nbh.lane[row] = [2, 2, 0, 1, 0, 0, 0]
    return scene, row


def test_layout_sizes_follow_the_paper_with_25_not_24():
    assert len(LAYOUTS['P_A']) == 25
    assert len(LAYOUTS['P_B']) == 21
    assert len(LAYOUTS['P_C']) == 27
    assert len(LAYOUTS['RAW_A']) == 25
    assert LAYOUTS['P_C'][:25] == LAYOUTS['P_A']
    with pytest.raises(ValueError):
        layout_features('P_Z')


def test_relative_features_hand_computed():
    scene, row = _one_row_nbh()
    names = layout_features('P_A')
    x = row_features(scene.nbh, scene.characteristics, names)[row]
    value = dict(zip(names, x))
    assert value['target.v'] == pytest.approx(20.0)
    assert value['old_preceding.ds'] == pytest.approx(30.0)
    assert value['old_preceding.dv'] == pytest.approx(-2.0)
    assert value['left_preceding.ds'] == pytest.approx(12.0)
    assert value['left_preceding.dv'] == pytest.approx(5.0)
    assert value['left_preceding.present'] == 1.0
    assert value['old_following.present'] == 0.0
    assert value['old_following.ds'] == 0.0 and value['old_following.dv'] == 0.0
    assert value['I_lcl'] == pytest.approx(scene.characteristics['incentive_left'][row])


def test_raw_layout_keeps_absolute_positions_and_lanes():
    scene, row = _one_row_nbh()
    names = layout_features('RAW_A')
    value = dict(zip(names, row_features(scene.nbh, scene.characteristics, names)[row]))
    assert value['target.s'] == pytest.approx(100.0)
    assert value['left_preceding.lane'] == 1.0
    assert value['right_following.s'] == 0.0


def test_invalid_characteristics_are_nan_then_training_mean():
    scene, row = _one_row_nbh()
    scene.characteristics['idm_valid'][row] = False
    names = layout_features('P_A')
    x = row_features(scene.nbh, scene.characteristics, names)
    t = names.index('T')
    assert np.isnan(x[row, t]) and np.isfinite(np.delete(x[:, t], row)).all()
    norm = Normalisation.fit(x)
    z = norm.apply(x)
    assert z[row, t] == 0.0
    assert np.isfinite(z).all()


def test_normalisation_hand_computed_and_constant_feature():
    x = np.array([[1.0, 5.0], [3.0, 5.0], [np.nan, 5.0]], dtype=np.float32)
    norm = Normalisation.fit(x)
    np.testing.assert_allclose(norm.mean, [2.0, 5.0])
    np.testing.assert_allclose(norm.std, [1.0, 1.0])
    np.testing.assert_allclose(norm.apply(np.array([[4.0, 6.0]])), [[2.0, 1.0]])


def _three_lane_traffic():
    """Twelve cars on three lanes for 4 s, some with a car ahead, all lanes used."""
    from lc_predictor.traffic.trajectories import Trajectories
    frames = np.arange(40)
    parts = []
    for k in range(12):
        lane = k % 3 + 1
        s0 = 30.0 * (k // 3)
        n = frames.size
        parts.append(Trajectories(
            vehicle_id=np.full(n, k + 1), frame=frames, time_s=frames * 0.1,
            s=s0 + (20.0 + k) * frames * 0.1, d=np.full(n, (lane - 0.5) * 3.66),
            v=np.full(n, 20.0 + k), a=np.zeros(n), length=np.full(n, 4.5),
            width=np.full(n, 1.8), lane=np.full(n, lane)))
    return Trajectories.concatenate(parts)


def test_one_feature_path_for_estimator_message_and_offline_characteristics():
    """Characteristics as the dataclass, as message arrays or without flags: the same rows."""
    from lc_predictor.estimation.characteristics import estimate_characteristics
    from lc_predictor.traffic.neighbourhood import build_neighbourhoods
    nbh = build_neighbourhoods(_three_lane_traffic(), lane_count=3)
    chars = estimate_characteristics(nbh)
    names = layout_features('P_A')
    training = row_features(nbh, chars, names)
    message = {'time_headway': chars.time_headway, 'max_acceleration': chars.max_acceleration,
               'incentive_left': chars.incentive_left, 'incentive_right': chars.incentive_right,
               'idm_valid': chars.idm_valid, 'left_lane_exists': chars.left_valid,
               'right_lane_exists': chars.right_valid}
    no_flags = {k: v for k, v in message.items() if not k.endswith('_lane_exists')}
    np.testing.assert_array_equal(row_features(nbh, message, names), training)
    np.testing.assert_array_equal(row_features(nbh, no_flags, names), training)
    left, right = names.index('I_lcl'), names.index('I_lcr')
    assert (~nbh.left_lane_exists).any() and (~nbh.right_lane_exists).any()
    np.testing.assert_array_equal(np.isnan(training[:, left]), ~nbh.left_lane_exists)
    np.testing.assert_array_equal(np.isnan(training[:, right]), ~nbh.right_lane_exists)
