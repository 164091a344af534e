"""Message conversions: round trips through rclpy serialisation, finite values, id rejection."""

from __future__ import annotations

from lc_predictor.nodes import conversions as conv
from lc_predictor.traffic.neighbourhood import Neighbourhoods, NUM_SLOTS
from lc_predictor_msgs.msg import (DrivingCharacteristicsArray, LaneChangePredictionArray,
                                   NeighbourhoodArray, TrackedObject, TrackedObjectArray)
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Header


def _header(sec: int = 12, nanosec: int = 300_000_000) -> Header:
    header = Header(frame_id='road')
    header.stamp.sec, header.stamp.nanosec = sec, nanosec
    return header


def _round_trip(msg: object) -> object:
    """Return msg after rclpy serialisation and back (what DDS does between processes)."""
    return deserialize_message(serialize_message(msg), type(msg))


def _neighbourhoods(n: int, seed: int = 0) -> Neighbourhoods:
    rng = np.random.default_rng(seed)
    shape = (n, NUM_SLOTS)
    present = rng.random(shape) < 0.7
    present[:, 0] = True

    def slot_values(low: float, high: float) -> np.ndarray:
        return np.where(present, rng.uniform(low, high, shape), 0.0)

    return Neighbourhoods(
        frame=np.full(n, 123), time_s=np.full(n, 12.3),
        ids=np.where(present, rng.integers(0, 2**32, shape), -1), present=present,
        s=slot_values(0, 1000), v=slot_values(0, 35), a=slot_values(-3, 3),
        lane=np.where(present, rng.integers(1, 7, shape), 0),
        length=np.where(present, rng.choice([4.5, 12.25], shape), 0.0),
        lateral_offset=slot_values(-1, 1), vd=slot_values(-1, 1),
        left_lane_exists=rng.random(n) < 0.5, right_lane_exists=rng.random(n) < 0.5)


def test_neighbourhoods_survive_serialisation_unchanged():
    nbh = _neighbourhoods(50)
    back = conv.neighbourhoods_from_msg(_round_trip(conv.neighbourhoods_to_msg(nbh, _header())))
    assert len(back) == 50
    for name in ('ids', 'present', 's', 'v', 'a', 'lane', 'lateral_offset', 'vd',
                 'left_lane_exists', 'right_lane_exists'):
        np.testing.assert_array_equal(getattr(back, name), getattr(nbh, name), err_msg=name)
    np.testing.assert_allclose(back.length, nbh.length, rtol=1e-7)  # float32 field
    assert back.frame.tolist() == [123] * 50 and np.allclose(back.time_s, 12.3)


def test_neighbourhoods_non_finite_become_zero_and_bad_ids_are_rejected_not_clipped():
    nbh = _neighbourhoods(4)
    nbh.present[:] = True
    nbh.ids[:] = np.arange(1, 4 * NUM_SLOTS + 1).reshape(4, NUM_SLOTS)
    nbh.s[0, 1], nbh.v[1, 0], nbh.length[2, 3] = np.nan, np.inf, 1e300
    nbh.ids[3, 2] = 2**32  # a neighbour id a uint32 field cannot hold
    rejected = []
    msg = _round_trip(conv.neighbourhoods_to_msg(nbh, _header(), on_rejected=rejected.append))
    assert rejected == [1]
    back = conv.neighbourhoods_from_msg(msg)
    assert back.target_id.tolist() == nbh.target_id[:3].tolist()
    assert back.s[0, 1] == 0.0 and back.v[1, 0] == 0.0
    assert np.isfinite(back.length[2, 3]) and back.length[2, 3] > 1e38
    empty = conv.neighbourhoods_to_msg(nbh.select(np.zeros(4, dtype=bool)), _header())
    assert len(conv.neighbourhoods_from_msg(_round_trip(empty))) == 0


def test_neighbourhoods_from_a_malformed_message_is_a_clear_error():
    msg = conv.neighbourhoods_to_msg(_neighbourhoods(3), _header())
    msg.position = msg.position[:-1]
    with pytest.raises(ValueError, match='position has 20 entries, expected 21'):
        conv.neighbourhoods_from_msg(msg)


def test_characteristics_round_trip_clip_and_reject():
    n = 5
    values = {name: np.linspace(-2.0, 2.0, n) for name in conv.CHARACTERISTIC_FIELDS}
    for name in conv._BOOL_FIELDS:
        values[name] = np.arange(n) % 2 == 0
    values['window_length'] = np.array([0, 5, 70_000, 30, 1])
    values['cluster_count'] = np.array([1.0, 2.0, np.nan, 4.0, 1e12])  # ints given as floats
    values['time_headway'] = np.array([1.0, np.nan, 2.0, -np.inf, 3.0])
    ids = np.array([7, -1, 9, 2**32 + 5, 11])
    rejected = []
    msg = _round_trip(conv.characteristics_to_msg(ids, values, _header(),
                                                  on_rejected=rejected.append))
    assert isinstance(msg, DrivingCharacteristicsArray) and rejected == [2]
    back_ids, back = conv.characteristics_from_msg(msg)
    assert back_ids.tolist() == [7, 9, 11]
    assert back['time_headway'].tolist() == [1.0, 2.0, 3.0]
    assert back['window_length'].tolist() == [0, 65535, 1]
    assert back['cluster_count'].tolist() == [1, 0, 65535]
    assert back['idm_valid'].dtype == bool and back['idm_valid'].tolist() == [True, True, True]
    assert set(back) == set(conv.CHARACTERISTIC_FIELDS)
    empty_ids, empty = conv.characteristics_from_msg(DrivingCharacteristicsArray())
    assert empty_ids.shape == (0,) and all(v.shape == (0,) for v in empty.values())


def test_predictions_are_distributions_and_bad_ids_are_left_out():
    p = np.array([[2.0, 1.0, 1.0], [np.nan, 0.5, 0.5], [0.0, 0.0, 0.0], [0.1, -0.1, 1.0],
                  [0.0, 0.0, 1.0], [0.2, 0.7, 0.1]])
    ids = [1, 2, 3, 4, 2**32, 6]
    rejected = []
    msg = _round_trip(conv.predictions_to_msg(ids, p, np.array([30, 10, 5, 70_000, 3, 1]),
                                              np.ones(6, dtype=bool), _header(),
                                              on_rejected=rejected.append))
    assert isinstance(msg, LaneChangePredictionArray) and rejected == [1]
    got = {m.vehicle_id: m for m in msg.predictions}
    assert sorted(got) == [1, 2, 3, 4, 6]
    rows = {vid: (m.probability_lane_change_left, m.probability_lane_change_right,
                  m.probability_lane_keep) for vid, m in got.items()}
    assert rows[1] == pytest.approx((0.5, 0.25, 0.25))
    for vid in (2, 3, 4):  # not a distribution: uniform
        assert rows[vid] == pytest.approx((1 / 3, 1 / 3, 1 / 3))
    assert got[6].maneuver == 1 and got[1].maneuver == 0
    assert got[4].history_length == 65535 and got[1].history_length == 30
    with pytest.raises(ValueError, match='2 vehicle ids but 6 probability rows'):
        conv.predictions_to_msg([1, 2], p, np.ones(6), np.ones(6, dtype=bool), _header())


def _tracker_message(n: int, frame_id: str, rng: np.random.Generator) -> TrackedObjectArray:
    """Return a tracker message of n objects with random values in every field."""
    msg = TrackedObjectArray(header=Header(frame_id=frame_id))
    msg.header.stamp.sec, msg.header.stamp.nanosec = -3, 999_999_999
    msg.objects = [TrackedObject(
        id=int(rng.integers(0, 2**32)), is_host=bool(rng.random() < 0.5), s=float(rng.normal()),
        d=float(rng.normal()), longitudinal_velocity=float(rng.normal()),
        has_lateral_velocity=bool(rng.random() < 0.5), lateral_velocity=float(rng.normal()),
        has_acceleration=bool(rng.random() < 0.5), longitudinal_acceleration=float(rng.normal()),
        length=float(rng.random()), width=float(rng.random()),
        lane_index=int(rng.integers(0, 256))) for _ in range(n)]
    return msg


def _assert_same_objects(got, expected) -> None:
    for name in expected.column_names():
        a, b = getattr(got, name), getattr(expected, name)
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True), name


@pytest.mark.parametrize('n', [0, 1, 2, 3, 100])
def test_serialized_tracker_messages_read_as_rclpy_reads_them(n):
    """The raw subscription's reader gives what rclpy's deserialisation gives, any alignment."""
    rng = np.random.default_rng(n)
    for frame_id in ('', 'r', 'ro', 'roa', 'road', 'odom_frame', '\u00e9t\u00e9'):
        data = serialize_message(_tracker_message(n, frame_id, rng))
        received = deserialize_message(data, TrackedObjectArray)  # float32 fields rounded
        header, objects = conv.objects_from_serialized(data)
        assert header == received.header
        _assert_same_objects(objects, conv.objects_from_msg(received))
        assert conv._parse_objects(memoryview(data)) is not None  # the fast path read it


def test_serialized_tracker_messages_that_are_not_plain_fall_back_or_fail(monkeypatch):
    data = serialize_message(_tracker_message(5, 'road', np.random.default_rng(0)))
    for bad in (data[:-9], b'\x00\x01\x00\x00' + bytes(10), b''):
        assert conv._parse_objects(memoryview(bad)) is None
        with pytest.raises(ValueError, match='not a serialized TrackedObjectArray'):
            conv.objects_from_serialized(bad)
    _assert_same_objects(conv.objects_from_serialized(data + bytes(8))[1],  # as rclpy does
                         conv.objects_from_msg(deserialize_message(data + bytes(8),
                                                                   TrackedObjectArray)))
    monkeypatch.setattr(conv, '_parse_objects', lambda data: None)  # e.g. big-endian: rclpy's
    header, objects = conv.header_and_objects(data)
    expected = deserialize_message(data, TrackedObjectArray)
    assert header == expected.header
    _assert_same_objects(objects, conv.objects_from_msg(expected))


def test_reused_prediction_entries_equal_fresh_ones():
    """A publisher's reused entries carry every field of the frame, as new entries would."""
    rng = np.random.default_rng(3)
    entries = []
    for n in (5, 2, 7, 0, 3):  # shrinking and growing frames
        ids = rng.choice(1000, n, replace=False)
        p = rng.random((n, 3))
        columns = {'horizon_s': 3.0, 'current_lane': rng.integers(1, 4, n),
                   'target_lane': rng.integers(0, 4, n), 'ttlc_s': rng.uniform(0, 3, n),
                   'ttlc_spread_s': np.where(rng.random(n) < 0.3, np.nan, 0.4),
                   'maneuver': rng.integers(0, 3, n)}
        history, valid = rng.integers(0, 40, n), rng.random(n) < 0.5
        fresh = conv.predictions_to_msg(ids, p, history, valid, _header(), **columns)
        reused = conv.predictions_to_msg(ids, p, history, valid, _header(), reuse=entries,
                                         **columns)
        assert len(reused.predictions) == n and reused == fresh
        assert all(a is b for a, b in zip(reused.predictions, entries))


def test_rejections_are_logged_without_a_handler_throttled(caplog):
    conv._LAST_FALLBACK_LOG.clear()
    for _ in range(3):
        conv.predictions_to_msg([-3], np.array([[0.2, 0.2, 0.6]]), np.ones(1), np.ones(1, bool),
                                _header())
    assert caplog.text.count('1 prediction(s) with an id outside') == 1


def test_objects_from_msg_columns():
    msg = TrackedObjectArray(header=_header())
    msg.objects = [TrackedObject(id=4, is_host=True, s=10.0, d=1.5, longitudinal_velocity=20.0,
                                 has_lateral_velocity=True, lateral_velocity=0.25,
                                 has_acceleration=False, longitudinal_acceleration=0.5,
                                 length=4.5, width=1.75, lane_index=2),
                   TrackedObject(id=9, s=-3.0, d=7.0, lane_index=0)]
    frame = conv.objects_from_msg(_round_trip(msg))
    assert frame.ids.tolist() == [4, 9] and frame.is_host.tolist() == [True, False]
    assert frame.s.tolist() == [10.0, -3.0] and frame.vd.tolist() == [0.25, 0.0]
    assert frame.has_vd.tolist() == [True, False] and frame.width.tolist() == [1.75, 0.0]
    assert frame.lane.tolist() == [2, 0] and frame.a.tolist() == [0.5, 0.0]
    assert len(conv.objects_from_msg(TrackedObjectArray())) == 0


def test_slot_count_of_the_message_matches_the_core():
    assert NeighbourhoodArray.SLOT_COUNT == NUM_SLOTS
