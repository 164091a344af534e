"""Tests of the feature layouts and the normalisation."""

from lc_predictor.model.features import (CHARACTERISTICS, layout_features, LAYOUTS,
                                         Normalisation, row_features)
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
    # P_D: P_C without the characteristics, in P_C's order
    assert len(LAYOUTS['P_D']) == 23
    assert LAYOUTS['P_D'] == tuple(n for n in LAYOUTS['P_C'] if n not in CHARACTERISTICS)
    assert LAYOUTS['P_D'][:21] == LAYOUTS['P_B']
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


def test_p_d_rows_need_no_characteristics_and_are_p_c_rows_without_them():
    scene, row = _one_row_nbh()
    p_c, p_d = layout_features('P_C'), layout_features('P_D')
    with_chars = row_features(scene.nbh, scene.characteristics, p_c)
    without = row_features(scene.nbh, None, p_d)
    assert without.shape == (len(scene.nbh), 23)
    np.testing.assert_array_equal(without, with_chars[:, [p_c.index(n) for n in p_d]])
    assert np.isfinite(without).all()  # nothing the estimator could mark invalid
    value = dict(zip(p_d, without[row]))
    assert value['target.lateral_offset'] == pytest.approx(scene.nbh.lateral_offset[row, 0])
    assert value['target.vd'] == pytest.approx(scene.nbh.vd[row, 0])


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


def _header(time_s: float):
    """Return a std_msgs Header stamped time_s."""
    from builtin_interfaces.msg import Time
    from std_msgs.msg import Header
    sec = int(time_s)
    return Header(stamp=Time(sec=sec, nanosec=int(round((time_s - sec) * 1e9))), frame_id='road')


def _message_rows(frames, lane_count: int, names):
    """
    Run (time, objects) frames through the nodes' path and return the feature rows.

    Adapter -> NeighbourhoodArray -> estimator -> DrivingCharacteristicsArray -> the predictor's
    alignment -> ``row_features``.
    """
    from lc_predictor.nodes.conversions import (characteristics_from_msg,
                                                characteristics_to_msg, neighbourhoods_from_msg,
                                                neighbourhoods_to_msg)
    from lc_predictor.stages import (AdapterSettings, AdapterStage, align_characteristics,
                                     EstimatorStage, from_message_values)
    from lc_predictor.traffic.tracked_objects import LaneGeometry
    adapter = AdapterStage(AdapterSettings(LaneGeometry(lane_count=lane_count)))
    estimator = EstimatorStage()
    ids, frame_of, rows = [], [], []
    for time_s, objects in frames:
        header = _header(time_s)
        for adapted in adapter.step(objects, time_s).outputs:
            nbh = neighbourhoods_from_msg(neighbourhoods_to_msg(adapted.neighbourhoods, header))
            for out in estimator.step(nbh, time_s).outputs:
                char_ids, values = characteristics_from_msg(
                    characteristics_to_msg(out.vehicle_ids, out.message_values(), header))
                chars = align_characteristics(nbh.target_id, char_ids,
                                              from_message_values(values))
                ids.append(nbh.target_id)
                frame_of.append(nbh.frame)
                rows.append(row_features(nbh, chars, names))
    return np.concatenate(ids), np.concatenate(frame_of), np.concatenate(rows)


def _assert_message_rows_equal_table_rows(traj, lane_count, frames, labels=None):
    """Compare every training window's last row with the row the nodes compute."""
    from lc_predictor.model.sources import dataset_from_trajectories, row_lookup
    names = layout_features('P_C')
    data = dataset_from_trajectories(traj, lane_count, 'P_C', lk_stride=1, min_steps=10,
                                     labels=labels, progress=False)
    ids, frame, online = _message_rows(frames, lane_count, names)
    at = row_lookup(ids, frame, data.vehicle_id, data.end_frame)
    assert len(data) > 100 and (at >= 0).all()
    table = data.features[data.end_rows()]
    np.testing.assert_array_equal(np.isnan(online[at]), np.isnan(table))
    np.testing.assert_array_equal(online[at], table)
    left = names.index('I_lcl')
    assert np.isnan(table[:, left]).any()  # vehicles on the leftmost lane were compared


def test_message_rows_equal_table_rows_on_the_bundled_bag():
    """The first 12 s of the bundled bag: node messages and the training table agree."""
    from pathlib import Path

    from lc_predictor.bag.convert import read_bag, read_traffic_bag
    from lc_predictor.nodes.conversions import objects_from_msg, stamp_seconds
    from lc_predictor.traffic.trajectories import Trajectories
    bag = Path(__file__).resolve().parents[1] / 'bags' / 'sumo_i80_demo'
    traj, labels = read_traffic_bag(bag)
    first = traj.frame.min()
    keep = traj.frame < first + 120
    traj = traj.select(keep)
    labels.label, labels.time_to_change_s = labels.label[keep], labels.time_to_change_s[keep]
    frames = []
    for topic, _, msg in read_bag(bag, ['/tracked_objects']):
        time_s = stamp_seconds(msg.header)
        if round(time_s / 0.1) < first + 120:
            frames.append((time_s, objects_from_msg(msg)))
    assert isinstance(traj, Trajectories) and len(frames) == 120
    _assert_message_rows_equal_table_rows(traj, 6, frames, labels)


def test_message_rows_equal_table_rows_on_a_real_recording(shared_path):
    """The shortest US-101 dev recording sent as a tracker would (positions, no lateral speed)."""
    shared_path('commonroad', 'commonroad_us101_dev.tar.xz')
    from lc_predictor.bag.convert import frame_slices
    from lc_predictor.traffic.causal_kinematics import apply_input_mode
    from lc_predictor.traffic.commonroad_import import load_dev_set
    from lc_predictor.traffic.tracked_objects import ObjectFrame
    recording = min(load_dev_set(smooth=False), key=lambda r: len(r.trajectories))
    raw = recording.trajectories
    raw.length = raw.length.astype(np.float32).astype(np.float64)  # a tracker sends float32
    raw.width = raw.width.astype(np.float32).astype(np.float64)
    frames = []
    for _, rows in frame_slices(raw):
        n = rows.size
        frames.append((float(raw.time_s[rows[0]]), ObjectFrame(
            ids=raw.vehicle_id[rows], is_host=np.zeros(n, bool), s=raw.s[rows], d=raw.d[rows],
            v=raw.v_raw[rows], vd=np.zeros(n), has_vd=np.zeros(n, bool), a=raw.a_raw[rows],
            has_a=np.ones(n, bool), length=raw.length[rows], width=raw.width[rows],
            lane=raw.lane[rows])))
    _assert_message_rows_equal_table_rows(apply_input_mode(raw, 'tracker'),
                                          recording.lane_count, frames)
