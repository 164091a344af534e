"""
What a planner reads in LaneChangePrediction: constants, horizon, lanes, time to lane change.

The manoeuvre constants exist in the .msg files and in ``lc_predictor.maneuvers``: they must
agree. The stage's lane and TTLC columns must reach the message (``predictions_to_msg``, as the
nodes' PredictionPublisher calls it), and marker ids must not collide for any uint32 track id.
"""

from __future__ import annotations

import re

from lc_predictor import maneuvers
from lc_predictor.bag.msg_types import msg_dir
from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.model.checkpoint import LoadedModel
from lc_predictor.model.features import layout_features, Normalisation
from lc_predictor.model.inference import Predictor
from lc_predictor.model.lstm import LaneChangeLSTM, set_deterministic
from lc_predictor.model.ttlc import bin_edges
from lc_predictor.nodes import conversions as conv
from lc_predictor.nodes.markers import marker_array, NAMESPACES
from lc_predictor.stages import (AdapterSettings, EstimatorSettings, PipelineStage,
                                 PredictorSettings)
from lc_predictor.traffic.tracked_objects import LaneGeometry, ObjectFrame
from lc_predictor_msgs.msg import LaneChangeLabel, LaneChangePrediction
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header
import torch

GEOMETRY = LaneGeometry(lane_count=3, ramp_lanes=0)


def _round_trip(msg: object) -> object:
    """Return msg after rclpy serialisation and back (what DDS does between processes)."""
    return deserialize_message(serialize_message(msg), type(msg))


def test_maneuver_constants_agree_between_messages_and_python():
    for name in ('LANE_CHANGE_LEFT', 'LANE_CHANGE_RIGHT', 'LANE_KEEP'):
        value = getattr(maneuvers, name)
        assert getattr(LaneChangePrediction, name) == value
        assert getattr(LaneChangeLabel, name) == value
    assert LaneChangeLabel.UNDEFINED == maneuvers.UNDEFINED
    assert LaneChangePrediction.LANE_NONE == maneuvers.LANE_NONE
    # the probabilities are listed in the class order the constants give
    fields = [f for f in LaneChangePrediction.get_fields_and_field_types()
              if f.startswith('probability_')]
    order = [maneuvers.LANE_CHANGE_LEFT, maneuvers.LANE_CHANGE_RIGHT, maneuvers.LANE_KEEP]
    assert [fields[k] for k in order] == ['probability_lane_change_left',
                                          'probability_lane_change_right',
                                          'probability_lane_keep']
    assert maneuvers.CLASS_NAMES == ('LCL', 'LCR', 'LK')


def test_every_prediction_field_is_commented_and_times_have_units():
    text = (msg_dir() / 'LaneChangePrediction.msg').read_text()
    lines = [line for line in text.splitlines() if line.strip() and not line.startswith('#')]
    fields = [line for line in lines if '=' not in line.split('#')[0]]
    assert len(fields) == len(LaneChangePrediction.get_fields_and_field_types())
    for line in fields:
        declaration, _, comment = line.partition('#')
        assert comment.strip(), f'field without a comment: {declaration.strip()}'
        kind = declaration.split()[0]
        if kind.startswith('float') or 'Duration' in kind:
            assert re.search(r'\(s\b|0\.\.1', comment), f'no unit: {line}'
    assert 'header.stamp' in text  # says where the stamp is


def test_target_lane_is_the_adjacent_lane_or_none_where_there_is_none():
    lcl, lcr, lk = maneuvers.LANE_CHANGE_LEFT, maneuvers.LANE_CHANGE_RIGHT, maneuvers.LANE_KEEP
    got = maneuvers.target_lanes(
        current_lane=[2, 1, 3, 3, 2, 3], maneuver=[lcl, lcl, lcr, lk, lcr, lcl],
        left_lane_exists=[True, False, True, True, True, True],
        right_lane_exists=[True, True, False, False, True, True])
    assert got.tolist() == [1, maneuvers.LANE_NONE, maneuvers.LANE_NONE, 3, 3, 2]
    with pytest.raises(ValueError, match='manoeuvres'):
        maneuvers.target_lanes([1], [3], [True], [True])


def test_predictions_message_carries_horizon_lanes_and_time_to_lane_change():
    header = Header(frame_id='road')
    header.stamp.sec, header.stamp.nanosec = 41, 700_000_000
    p = np.array([[0.7, 0.2, 0.1], [0.1, 0.1, 0.8], [np.nan, 0.5, 0.5], [0.2, 0.7, 0.1]])
    ids = [3, 4, 2**32, 6]  # the third id does not fit uint32: left out
    msg = _round_trip(conv.predictions_to_msg(
        ids, p, np.full(4, 30), np.ones(4, bool), header, horizon_s=3.0,
        current_lane=np.array([2, 3, 1, 300]), target_lane=np.array([1, 3, 0, 7]),
        ttlc_s=np.array([1.25, 2.0, 1.0, np.nan]), ttlc_spread_s=np.array([0.5, np.inf, 0.1, 0.2]),
        on_rejected=lambda count: None))
    assert msg.header.stamp.sec == 41 and msg.header.stamp.nanosec == 700_000_000
    got = {m.vehicle_id: m for m in msg.predictions}
    assert sorted(got) == [3, 4, 6]
    for m in got.values():
        assert (m.horizon.sec, m.horizon.nanosec) == (3, 0)
    assert (got[3].current_lane, got[3].target_lane) == (2, 1)
    assert (got[4].current_lane, got[4].target_lane) == (3, 3)
    assert got[6].current_lane == 255  # clipped to uint8, not wrapped
    assert got[3].has_time_to_lane_change and got[3].time_to_lane_change == 1.25
    assert got[3].time_to_lane_change_std == 0.5
    assert not got[4].has_time_to_lane_change  # a time without a finite spread is not a time
    assert not got[6].has_time_to_lane_change  # nor is a non-finite time
    assert got[6].time_to_lane_change == 0.0 and got[6].time_to_lane_change_std == 0.0
    # without a TTLC head and without lanes: flagged, zeros
    plain = conv.predictions_to_msg([5, 8], p[:2], np.full(2, 30), np.ones(2, bool), header,
                                    horizon_s=2.5)
    for m in plain.predictions:
        assert not m.has_time_to_lane_change and m.time_to_lane_change == 0.0
        assert (m.current_lane, m.target_lane) == (0, maneuvers.LANE_NONE)
        assert (m.horizon.sec, m.horizon.nanosec) == (2, 500_000_000)
    # a row that is not a distribution has no target lane
    bad = conv.predictions_to_msg([9], [[np.nan, 0.5, 0.5]], [30], [True], header,
                                  current_lane=[2], target_lane=[3])
    assert bad.predictions[0].target_lane == maneuvers.LANE_NONE
    with pytest.raises(ValueError, match='2 vehicle ids but 3 entries'):
        conv.predictions_to_msg([1, 2], p[:2], [30, 30], [True, True], header,
                                current_lane=[1, 2, 3])


def _scene(k: int) -> ObjectFrame:
    """Return five cars in three lanes at step k (10 Hz, 20 m/s)."""
    ids = np.arange(1, 6)
    lane = np.array([1, 2, 3, 1, 2])
    return ObjectFrame(ids=ids, is_host=np.zeros(5, bool), s=100.0 + 2.0 * k + 25.0 * ids,
                       d=(lane - 0.5) * GEOMETRY.lane_width_m, v=np.full(5, 20.0),
                       vd=np.zeros(5), has_vd=np.ones(5, bool), a=np.zeros(5),
                       has_a=np.ones(5, bool), length=np.full(5, 4.5), width=np.full(5, 1.8),
                       lane=lane)


def _model(ttlc: bool) -> Predictor:
    """Return an untrained P_A model, with or without a 0.5 s-bin TTLC head over 3 s."""
    set_deterministic(0)
    names = layout_features('P_A')
    edges = tuple(bin_edges(3.0).tolist()) if ttlc else None
    lstm = LaneChangeLSTM(len(names), hidden_size=16, ttlc_bins=len(edges) - 1 if ttlc else 0)
    return Predictor(LoadedModel(lstm.eval(), Normalisation(np.zeros(len(names), np.float32),
                                                            np.ones(len(names), np.float32)),
                                 names, 'P_A', 3.0, 30, {}, {}, edges))


@pytest.mark.parametrize('ttlc', [False, True])
def test_stage_output_has_lanes_horizon_and_the_models_time_to_lane_change(ttlc):
    model = _model(ttlc)
    stage = PipelineStage(model, AdapterSettings(GEOMETRY),
                          EstimatorSettings(EstimatorConfig(population=6, generations=1)),
                          PredictorSettings(min_history_steps=3))
    for k in range(5):
        (out,) = stage.step(_scene(k), 20.0 + 0.1 * k).outputs
    pred = out.predictor
    assert pred.horizon_s == 3.0 and pred.vehicle_ids.tolist() == [1, 2, 3, 4, 5]
    assert pred.current_lane.tolist() == [1, 2, 3, 1, 2]
    maneuver = pred.probabilities.argmax(axis=1)
    assert pred.target_lane.tolist() == maneuvers.target_lanes(
        pred.current_lane, maneuver, [False, True, True, False, True],
        [True, True, False, True, True]).tolist()
    if not ttlc:
        assert pred.ttlc_s is None and pred.ttlc_spread_s is None
        return
    hidden, length = stage.predictor.streams.hidden(pred.vehicle_ids)
    np.testing.assert_array_equal(length, pred.history_length)
    with torch.no_grad():  # the torch model's own heads on the streamed state
        h = torch.from_numpy(hidden)
        p, mean, spread = model.outputs(model.model.fc(h).numpy(), model.model.ttlc(h).numpy())
    np.testing.assert_allclose(pred.probabilities, p, atol=1e-6)
    np.testing.assert_allclose(pred.ttlc_s, mean, atol=1e-5)
    np.testing.assert_allclose(pred.ttlc_spread_s, spread, atol=1e-5)
    assert np.all((mean > 0) & (mean < 3)) and np.all(spread > 0)


def test_marker_ids_do_not_collide_for_any_uint32_track_id():
    stage = PipelineStage(_model(False), AdapterSettings(GEOMETRY),
                          EstimatorSettings(EstimatorConfig(population=6, generations=1)),
                          PredictorSettings(min_history_steps=1))
    pred = stage.step(_scene(0), 1.0).outputs[0].predictor
    # the same arrays with ids that alias each other modulo 2**31, and one outside uint32
    pred.vehicle_ids = np.array([5, 2**31 + 5, 2**31 - 1, 2**32 - 1, 2**32 + 5])
    markers = marker_array(pred, Header(frame_id='road'), GEOMETRY.lane_width_m).markers[1:]
    keys = [(m.ns, m.id) for m in markers]
    assert keys == [(NAMESPACES[0], 5), (NAMESPACES[1], 5), (NAMESPACES[0], 2**31 - 1),
                    (NAMESPACES[1], 2**31 - 1)]
    assert len(set(keys)) == len(keys)
