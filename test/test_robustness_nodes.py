"""
Robustness of the nodes: fuzzed messages in-process, faults and bad parameters with processes.

In-process tests build each node in a private rclpy context (ROS domains 60-79), call its
callbacks with crafted messages (NaN and inf, huge values, 2,000 objects, duplicate and swapped
ids, stamps going backwards or jumping by minutes, empty arrays) and check every message the
node publishes: all floats finite, probabilities a distribution, and the node still answers a
good message correctly afterwards. Process tests check the exit code and the one-line error of
a missing or corrupt checkpoint, a bad bag and an out-of-range parameter, and that a node
restarted mid-stream answers again.
"""

from __future__ import annotations

import array
import math

from diagnostic_msgs.msg import DiagnosticStatus
from hypothesis import given, HealthCheck, settings, strategies as st
from lc_predictor.bag.convert import write_traffic_bag
from lc_predictor.nodes.common import MALFORMED_MESSAGE, warn_events
from lc_predictor.nodes.conversions import neighbourhoods_from_msg
from lc_predictor.nodes.estimator import Estimator
from lc_predictor.nodes.launcher import NodeProcess
from lc_predictor.nodes.pipeline import FusedPipeline
from lc_predictor.nodes.predictor import LaneChangePredictorNode
from lc_predictor.nodes.tracker_adapter import TrackerAdapter
from lc_predictor.stages import Events
from lc_predictor.stages.predictor import NO_CHARACTERISTICS
from lc_predictor.stages.time_gate import LATE, SAME_FRAME, STRAY
from lc_predictor.traffic.neighbourhood import LEFT_FOLLOWING, OLD_PRECEDING, TARGET
from lc_predictor.traffic.trajectories import Trajectories
from lc_predictor_msgs.msg import (DrivingCharacteristics, DrivingCharacteristicsArray,
                                   LaneChangePredictionArray, NeighbourhoodArray, TrackedObject,
                                   TrackedObjectArray)
import numpy as np
import pytest
import rclpy
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import neighbour_ids, RosGraph
from rosbags.rosbag2 import StoragePlugin, Writer

pytestmark = pytest.mark.ros

FUZZ = settings(max_examples=25, deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
BAD_FLOATS = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -1.0, 1e300,
                                        -1e300, 1e7, 91.0]),
                       st.floats(-10.0, 100.0), st.floats(allow_nan=True, allow_infinity=True))
FLOAT32 = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -3.0, 3e38]),
                    st.floats(0.0, 40.0, width=32))


def _floats_of(msg: object) -> list[float]:
    """Return every float field of a message, recursively (sequences included)."""
    out = []
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if isinstance(value, float):
            out.append(value)
        elif isinstance(value, array.array) and value.typecode in 'fd':
            out.extend(value)
        elif hasattr(value, 'get_fields_and_field_types'):
            out.extend(_floats_of(value))
        elif isinstance(value, (list, tuple)):
            for item in value:
                if hasattr(item, 'get_fields_and_field_types'):
                    out.extend(_floats_of(item))
                elif isinstance(item, float):
                    out.append(item)
    return out


def _all_finite(msg: object) -> bool:
    return all(math.isfinite(x) for x in _floats_of(msg))


class InProcess:
    """
    A node in a private context, with everything it publishes captured per publisher.

    Captured serialized at publish, as DDS takes it (a publisher may reuse its messages).
    """

    def __init__(self, factory, domain_id: int, parameters: dict | None = None) -> None:
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        overrides = [Parameter(k, value=v) for k, v in (parameters or {}).items()]
        self.node = factory(context=self.context, parameter_overrides=overrides)
        self.sent: dict[str, list] = {}
        self._types: dict[str, type] = {}
        for attr in ('_publisher', '_markers'):
            publisher = getattr(self.node, attr, None)
            if publisher is not None:
                sent = self.sent[attr] = []
                self._types[attr] = publisher.msg_type
                publisher.publish = lambda msg, sent=sent: sent.append(serialize_message(msg))
                publisher.get_subscription_count = lambda: 1  # markers go to subscribers only

    def take(self, attr: str = '_publisher') -> list:
        out, self.sent[attr][:] = list(self.sent[attr]), []
        return [deserialize_message(data, self._types[attr]) for data in out]

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


@pytest.fixture(scope='module')
def model_path(tiny_model_path) -> str:
    """Return the tiny untrained checkpoint as a parameter string."""
    return str(tiny_model_path)


@pytest.fixture(scope='module')
def adapter():
    # one frame per message: the fuzzing sends messages with unrelated stamps (resampling of a
    # stream: test_fused_node_answers_20_hz_input..., test_map_input_nodes, test_resampling)
    node = InProcess(TrackerAdapter, 60, {'lane_count': 3, 'ramp_lanes': 0,
                                          'resample_input': False})
    yield node
    node.close()


def _objects(stamp_s: float, items: list[tuple]) -> TrackedObjectArray:
    """Return a tracker message of (id, s, d, v, lane[, length]) items."""
    msg = TrackedObjectArray()
    msg.header.stamp.sec = int(math.floor(stamp_s))
    msg.header.stamp.nanosec = int(round((stamp_s - math.floor(stamp_s)) * 1e9)) % 10**9
    for item in items:
        vid, s, d, v, lane = item[:5]
        msg.objects.append(TrackedObject(
            id=vid, s=s, d=d, longitudinal_velocity=v, length=item[5] if len(item) > 5 else 4.5,
            width=1.8, lane_index=lane, has_acceleration=True, longitudinal_acceleration=v,
            has_lateral_velocity=True, lateral_velocity=v))
    return msg


GOOD_SCENE = [(1, 100.0, 1.8, 20.0, 1), (2, 60.0, 1.8, 20.0, 1), (3, 80.0, 5.5, 20.0, 0)]


def _check_good_answer(adapter: InProcess, stamp_s: float) -> None:
    """Assert the adapter answers the reference scene of test_node_processes correctly."""
    adapter.node.objects_callback(_objects(stamp_s, GOOD_SCENE))
    (msg,) = adapter.take()
    by_id = neighbour_ids(msg)
    assert sorted(by_id) == [1, 2, 3]
    assert by_id[2]['old_preceding'] == 1 and by_id[2]['right_preceding'] == 3
    nbh = neighbourhoods_from_msg(msg)
    assert nbh.lane[nbh.target_id == 3, TARGET].tolist() == [2]


@FUZZ
@given(items=st.lists(st.tuples(st.integers(0, 8), BAD_FLOATS, BAD_FLOATS, BAD_FLOATS,
                                st.integers(0, 255), FLOAT32), max_size=20),
       stamp=st.one_of(st.floats(0.0, 1e5), st.sampled_from([0.0, 2.0**31 - 1])))
def test_adapter_publishes_only_finite_unique_neighbourhoods(adapter, items, stamp):
    adapter.node.stage.gate.reset()  # random stamps: each example is a first message
    adapter.node.objects_callback(_objects(stamp, items))
    (msg,) = adapter.take()
    assert _all_finite(msg)
    nbh = neighbourhoods_from_msg(msg)
    assert len(nbh.target_id) == len(set(nbh.target_id.tolist()))
    assert np.all((nbh.lane[:, TARGET] >= 1) & (nbh.lane[:, TARGET] <= 3))


def test_adapter_reads_serialized_input_as_messages_and_counts_garbage(adapter):
    """The raw subscription's bytes give what the message gives; bytes that are none, a drop."""
    adapter.node.stage.gate.reset()
    adapter.node.objects_callback(_objects(7.0, GOOD_SCENE))
    sent = _objects(7.1, GOOD_SCENE)
    sent.header.frame_id = 'odom'
    adapter.node.objects_callback(serialize_message(sent))
    from_message, from_bytes = adapter.take()
    assert neighbour_ids(from_bytes) == neighbour_ids(from_message)
    assert from_bytes.header == sent.header
    dropped = adapter.node.diagnostics.dropped[MALFORMED_MESSAGE]
    adapter.node.objects_callback(b'\x00\x01\x00\x00' + b'\xff' * 30)
    assert adapter.take() == []
    assert adapter.node.diagnostics.dropped[MALFORMED_MESSAGE] == dropped + 1


def test_adapter_survives_big_empty_swapped_and_time_jumps(adapter):
    adapter.node.stage.gate.reset()
    rng = np.random.default_rng(0)
    big = [(int(i), float(s), float(d), float(v), 0) for i, s, d, v in zip(
        rng.permutation(100_000)[:2000], rng.uniform(0, 8000, 2000),
        rng.uniform(0, 3 * 3.66, 2000), rng.uniform(0, 35, 2000))]
    adapter.node.objects_callback(_objects(5.0, big))
    (msg,) = adapter.take()
    assert len(neighbourhoods_from_msg(msg)) == 2000 and _all_finite(msg)
    adapter.node.objects_callback(_objects(5.1, []))
    assert len(neighbourhoods_from_msg(adapter.take()[0])) == 0
    swapped = [(2, 100.0, 1.8, 20.0, 1), (1, 60.0, 1.8, 20.0, 1), (3, 80.0, 5.5, 20.0, 0)]
    for stamp in (5.2, 1.0, 400.0, 400.1):  # on, back (late), minutes ahead, confirmed
        adapter.node.objects_callback(_objects(stamp, swapped))
    sent = adapter.take()
    assert [neighbour_ids(m)[1]['old_preceding'] for m in sent] == [2, 2, 2]
    assert [m.header.stamp.sec for m in sent] == [5, 400, 400]
    assert adapter.node.diagnostics.dropped[LATE] == 1
    _check_good_answer(adapter, 401.0)


def _neighbourhoods(stamp_s: float, rows: list[tuple]) -> NeighbourhoodArray:
    """
    Return a NeighbourhoodArray of (target id, s, v, leader s, leader v) rows, lane 2 of 3.

    Written field by field, not by conversions.neighbourhoods_to_msg, so bad values reach the
    node as they are.
    """
    msg = NeighbourhoodArray()
    msg.header.stamp.sec = int(math.floor(stamp_s))
    msg.header.stamp.nanosec = int(round((stamp_s - math.floor(stamp_s)) * 1e9)) % 10**9
    size = NeighbourhoodArray.SLOT_COUNT * len(rows)
    present, ids, lane = [False] * size, [0] * size, [0] * size
    position, velocity, length = [0.0] * size, [0.0] * size, [0.0] * size
    for i, (vid, s, v, s_lead, v_lead) in enumerate(rows):
        for slot, state in ((TARGET, (vid, s, v, 2)),
                            (OLD_PRECEDING, (vid + 1000, s_lead, v_lead, 2)),
                            (LEFT_FOLLOWING, (vid + 2000, s - 10.0, v, 1))):
            j = NeighbourhoodArray.SLOT_COUNT * i + slot
            present[j], length[j] = True, 4.5
            ids[j], position[j], velocity[j], lane[j] = state
    msg.present, msg.id, msg.lane = present, array.array('I', ids), array.array('B', lane)
    msg.position, msg.velocity = array.array('d', position), array.array('d', velocity)
    msg.length = array.array('f', length)
    msg.acceleration = msg.lateral_offset = msg.lateral_velocity = array.array('d', [0.0] * size)
    msg.left_lane_exists = msg.right_lane_exists = [True] * len(rows)
    return msg


def _follow_rows(k: int) -> list[tuple]:
    """Return three well-behaved car-following targets at step k."""
    return [(vid, 100.0 * vid + 2.0 * k, 20.0, 100.0 * vid + 2.0 * k + 30.0, 20.5)
            for vid in (1, 2, 3)]


@pytest.fixture(scope='module')
def estimator():
    node = InProcess(Estimator, 61, {'population': 6, 'generations': 1})
    yield node
    node.close()


@FUZZ
@given(rows=st.lists(st.tuples(st.integers(0, 5), BAD_FLOATS, BAD_FLOATS, BAD_FLOATS,
                               BAD_FLOATS), max_size=8),
       stamp=st.floats(0.0, 1e5))
def test_estimator_publishes_only_finite_characteristics(estimator, rows, stamp):
    estimator.node.stage.gate.reset()  # random stamps: each example is a first message
    estimator.node.neighbourhoods_callback(_neighbourhoods(stamp, rows))
    (msg,) = estimator.take()
    assert _all_finite(msg)
    ids = [c.vehicle_id for c in msg.characteristics]
    assert len(ids) == len(set(ids)) == len({r[0] for r in rows})


def test_estimator_resets_on_time_jumps_and_keeps_working(estimator):
    estimator.node.stage.gate.reset()
    before = estimator.node.stage.resets
    # a first frame, far back and on (a loop, confirmed), minutes ahead and on (confirmed)
    for stamp in (1000.0, 10.0, 10.1, 600.0, 600.1):
        estimator.node.neighbourhoods_callback(_neighbourhoods(stamp, _follow_rows(0)))
    resets = estimator.node.stage.resets
    assert resets == before + 2
    for k in range(40):
        estimator.node.neighbourhoods_callback(_neighbourhoods(600.2 + 0.1 * k, _follow_rows(k)))
    msgs = estimator.take()
    assert msgs and all(_all_finite(m) for m in msgs)
    last = msgs[-1].characteristics
    assert [c.vehicle_id for c in last] == [1, 2, 3]
    # full windows: no reset after the confirmed jump (validity depends on identifiability)
    assert all(c.window_length > 20 for c in last)
    assert estimator.node.stage.resets == resets


def _chars(stamp_s: float, ids: list[int], valid: bool = True) -> DrivingCharacteristicsArray:
    msg = DrivingCharacteristicsArray()
    msg.header.stamp.sec = int(math.floor(stamp_s))
    msg.header.stamp.nanosec = int(round((stamp_s - math.floor(stamp_s)) * 1e9)) % 10**9
    for vid in ids:
        msg.characteristics.append(DrivingCharacteristics(
            vehicle_id=vid, time_headway=1.2, max_acceleration=1.5, acceleration_exponent=4.0,
            idm_valid=valid, incentive_left=0.1, incentive_right=-0.2, left_lane_exists=True,
            right_lane_exists=True))
    return msg


@pytest.fixture(scope='module')
def predictor(model_path):
    node = InProcess(LaneChangePredictorNode, 62,
                     {'model_path': model_path, 'min_history_steps': 1})
    yield node
    node.close()


def _check_predictions(msg: LaneChangePredictionArray) -> None:
    assert _all_finite(msg)
    for p in msg.predictions:
        total = (p.probability_lane_change_left + p.probability_lane_change_right
                 + p.probability_lane_keep)
        assert abs(total - 1.0) < 1e-4 and p.maneuver in (0, 1, 2)


@FUZZ
@given(rows=st.lists(st.tuples(st.integers(0, 5), BAD_FLOATS, BAD_FLOATS, BAD_FLOATS,
                               BAD_FLOATS), max_size=8),
       stamp=st.floats(0.0, 1e5))
def test_predictor_publishes_only_finite_predictions_and_markers(predictor, rows, stamp):
    ids = sorted({r[0] for r in rows})
    predictor.node.stage.gate.reset()  # random stamps: each example is a first message
    predictor.node.neighbourhoods_callback(_neighbourhoods(stamp, rows))
    predictor.node.characteristics_callback(_chars(stamp, ids))
    for msg in predictor.take():
        _check_predictions(msg)
    for markers in predictor.take('_markers'):
        assert _all_finite(markers)


def test_predictor_without_estimator_publishes_nothing_it_cannot_stand_behind(model_path):
    strict = InProcess(LaneChangePredictorNode, 63,
                       {'model_path': model_path, 'min_history_steps': 1,
                        'max_pending_frames': 3})
    flagged = InProcess(LaneChangePredictorNode, 64,
                        {'model_path': model_path, 'min_history_steps': 1,
                         'max_pending_frames': 3, 'predict_without_characteristics': True})
    try:
        for k in range(10):
            for node in (strict, flagged):
                node.node.neighbourhoods_callback(_neighbourhoods(1.0 + 0.1 * k,
                                                                  _follow_rows(k)))
        assert strict.take() == []
        assert strict.node.diagnostics.dropped[NO_CHARACTERISTICS] == 7
        published = flagged.take()
        assert len(published) == 7
        for msg in published:
            _check_predictions(msg)
            assert msg.predictions and not any(p.characteristics_valid
                                               for p in msg.predictions)
        # once the estimator runs, the strict node predicts, flagged valid
        strict.node.characteristics_callback(_chars(3.0, [1, 2, 3]))
        strict.node.neighbourhoods_callback(_neighbourhoods(3.0, _follow_rows(20)))
        (msg,) = strict.take()
        assert [p.characteristics_valid for p in msg.predictions] == [True] * 3
    finally:
        strict.close()
        flagged.close()


def test_predictor_restarts_histories_on_a_looping_bag(predictor):
    predictor.take()
    late = predictor.node.diagnostics.dropped[LATE]
    for stamp in [50.0 + 0.1 * k for k in range(5)] + [50.2, 1.0, 1.1, 900.0, 900.1]:
        predictor.node.characteristics_callback(_chars(stamp, [1, 2, 3]))
        predictor.node.neighbourhoods_callback(_neighbourhoods(stamp, _follow_rows(0)))
    lengths = [[p.history_length for p in m.predictions] for m in predictor.take()]
    # 5 consecutive frames, the late copy of 50.2 dropped and counted, the loop back (confirmed
    # by the next frame) restarts the histories, and so does the jump ahead
    assert lengths == [[k] * 3 for k in range(1, 6)] + [[1] * 3, [2] * 3] * 2
    assert predictor.node.diagnostics.dropped[LATE] == late + 1


@pytest.mark.parametrize('factory, name, value, needle', [
    (TrackerAdapter, 'lane_width_m', 9.0, '6.0'),
    (Estimator, 'politeness', 2.0, '1.0'),
    (LaneChangePredictorNode, 'min_history_steps', 0, '30')])
def test_dynamic_changes_are_refused_as_read_only(factory, name, value, needle, model_path):
    node = InProcess(factory, 65, {'model_path': model_path}
                     if factory is LaneChangePredictorNode else {})
    try:
        before = node.node.get_parameter(name).value
        in_range = before + (1 if isinstance(before, int) else 0.1)
        for new in (value, in_range):
            result = node.node.set_parameters([Parameter(name, value=new)])[0]
            assert not result.successful and 'read-only' in result.reason
        assert node.node.get_parameter(name).value == before
        assert needle in node.node.describe_parameter(name).description  # the range is told
    finally:
        node.close()


def _one_line_error(process: NodeProcess, rc: int, *needles: str) -> None:
    code = process.wait(40.0)
    _, stderr = process.output()
    assert code == rc, stderr
    assert 'Traceback' not in stderr
    errors = [line for line in stderr.splitlines() if 'error' in line.lower()]
    assert len(errors) == 1, stderr
    for needle in needles:
        assert needle in errors[0], stderr


@pytest.mark.parametrize('name, args, needles', [
    ('tracker_adapter', ['-p', 'target_selection:=nearest'], ('target_selection', 'host_range')),
    ('estimator', ['-p', 'population:=1'], ('population', '500')),
    ('predictor', ['-p', 'forget_after_s:=0.0'], ('forget_after_s', '600'))])
def test_out_of_range_start_up_parameters_exit_2_with_the_range(name, args, needles):
    _one_line_error(NodeProcess(name, domain_id=66, ros_args=args), 2, *needles)


def test_missing_and_corrupt_checkpoints_exit_2_naming_the_file(tmp_path, model_path):
    corrupt = tmp_path / 'corrupt.pt'
    corrupt.write_bytes(b'\x00not a checkpoint' * 10)
    truncated = tmp_path / 'truncated.pt'
    truncated.write_bytes(open(model_path, 'rb').read()[:3000])
    processes = [(path, NodeProcess('predictor', domain_id=67,
                                    ros_args=['-p', f'model_path:={path}']))
                 for path in (tmp_path / 'missing.pt', corrupt, truncated)]
    for path, process in processes:
        _one_line_error(process, 2, str(path))


def _bag_with_unknown_type(path) -> None:
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/mystery', 'mystery_msgs/msg/Thing',
                                           msgdef='int32 x', rihs01='RIHS01_' + '0' * 64)
        writer.write(connection, 1, b'\x00\x01\x00\x00\x07\x00\x00\x00')


def test_bad_bags_exit_1_naming_the_file(tmp_path):
    good = tmp_path / 'good'
    n = 40
    write_traffic_bag(good, Trajectories(
        vehicle_id=np.arange(n) % 4, frame=np.arange(n) // 4, time_s=(np.arange(n) // 4) * 0.1,
        s=np.arange(n, dtype=float), d=np.full(n, 1.8), v=np.full(n, 10.0), a=np.zeros(n),
        length=np.full(n, 4.5), width=np.full(n, 1.8), lane=np.ones(n)))
    truncated = tmp_path / 'truncated'
    truncated.mkdir()
    (truncated / 'metadata.yaml').write_bytes((good / 'metadata.yaml').read_bytes())
    mcap = next(good.glob('*.mcap'))
    (truncated / mcap.name).write_bytes(mcap.read_bytes()[:400])
    unknown = tmp_path / 'unknown'
    _bag_with_unknown_type(unknown)
    processes = [(path, NodeProcess('replay', [str(path), '--subscriber-timeout', '0.1'],
                                    domain_id=68))
                 for path in (good, tmp_path / 'missing', truncated, unknown)]
    for path, process in processes[1:]:
        _one_line_error(process, 1, str(path))
    assert processes[0][1].wait(40.0) == 0, processes[0][1].output()[1]
    assert 'played 10 messages' in processes[0][1].output()[1]


def test_adapter_restarted_mid_stream_recovers():
    graph = RosGraph(69)
    received = []
    graph.node.create_subscription(NeighbourhoodArray, 'neighbourhoods', received.append,
                                   QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE))
    publisher = graph.node.create_publisher(TrackedObjectArray, 'tracked_objects', 10)
    try:
        stamp = 0.0
        for run in range(2):
            received.clear()
            with NodeProcess('tracker_adapter', domain_id=69,
                             ros_args=['-p', 'lane_count:=2', '-p', 'ramp_lanes:=0']) as node:
                assert graph.spin_until(lambda: publisher.get_subscription_count() > 0, 20.0)
                while len(received) < 5 and stamp < 300.0:
                    stamp += 0.1
                    publisher.publish(_objects(stamp, GOOD_SCENE))
                    graph.spin_until(lambda: False, 0.05)
                assert node.stop() == 0, node.output()[1]
            assert len(received) >= 5, f'run {run}: {len(received)} messages'
            assert all(sorted(neighbour_ids(m)) == [1, 2, 3] for m in received)
            graph.spin_until(lambda: publisher.get_subscription_count() == 0, 5.0)
    finally:
        graph.close()


def test_estimator_answers_two_inputs_in_one_frame_without_reset(estimator):
    rows = [(1, 100.0, 20.0, 130.0, 20.0)]
    for k in range(5):
        estimator.node.neighbourhoods_callback(_neighbourhoods(500.0 + 0.1 * k, rows))
    resets = estimator.node.stage.resets
    estimator.node.neighbourhoods_callback(_neighbourhoods(500.42, rows))  # jitter: frame 5004
    estimator.node.neighbourhoods_callback(_neighbourhoods(500.44, rows))  # same frame again
    sent = estimator.take()
    assert len(sent) == 7  # every input answered
    assert [m.header.stamp.nanosec for m in sent[-2:]] == [420_000_000, 440_000_000]
    assert estimator.node.stage.resets == resets
    estimator.node.neighbourhoods_callback(_neighbourhoods(400.0, rows))  # a bag that loops
    estimator.node.neighbourhoods_callback(_neighbourhoods(400.1, rows))  # ... confirmed
    assert len(estimator.take()) == 2
    assert estimator.node.stage.resets == resets + 1


def test_a_malformed_neighbourhoods_message_is_dropped_and_counted(estimator, predictor):
    for node in (estimator, predictor):
        msg = _neighbourhoods(700.0, _follow_rows(0))
        msg.position = msg.position[:-1]  # columns of different lengths
        node.node.neighbourhoods_callback(msg)
        assert node.node.diagnostics.dropped[MALFORMED_MESSAGE] >= 1
    assert estimator.take() == []


@pytest.fixture
def fused(model_path):
    node = InProcess(FusedPipeline, 70, {
        'predictor.model_path': model_path, 'predictor.min_history_steps': 1,
        'estimator.population': 6, 'estimator.generations': 1, 'adapter.lane_count': 3,
        'adapter.ramp_lanes': 0})
    yield node
    node.close()


def _scene_at(k: int) -> list[tuple]:
    return [(vid, s + 2.0 * k, d, v, lane) for vid, s, d, v, lane in GOOD_SCENE]


def _stamps(msgs: list) -> list[float]:
    return [round(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, 3) for m in msgs]


def test_fused_node_loses_no_frame_to_a_stray_stamp(fused):
    frames = [10.0 + 0.1 * k for k in range(30)]
    for k, stamp in enumerate(frames):
        fused.node.objects_callback(_objects(stamp, _scene_at(k)))
        if k in (10, 20):  # one message 3 s ahead, one 3 s behind
            fused.node.objects_callback(_objects(stamp + (3.05 if k == 10 else -3.05),
                                                 _scene_at(k)))
    sent = fused.take()
    assert _stamps(sent) == [round(t, 3) for t in frames]  # every frame answered, in order
    assert [len(m.predictions) for m in sent[-1:]] == [3]
    assert max(p.history_length for p in sent[-1].predictions) == 30  # no history restart
    dropped = fused.node.diagnostics.dropped
    assert dropped[STRAY] == 1 and dropped[LATE] == 1


def test_fused_node_answers_20_hz_input_and_counts_shared_frames(fused):
    for k in range(30):
        fused.node.objects_callback(_objects(50.0 + 0.05 * k + 0.001, _scene_at(k // 2)))
    sent = fused.take()  # resampled: one answer per 0.1 s grid frame, stamped with its time
    assert _stamps(sent) == [round(50.0 + 0.1 * k, 3) for k in range(15)]
    assert all(len(m.predictions) == 3 for m in sent)
    assert not fused.node.diagnostics.noted[SAME_FRAME]  # resampled: the normal case, no note
    assert not fused.node.diagnostics.dropped


def test_adapter_node_selects_targets_in_host_range():
    node = InProcess(TrackerAdapter, 71, {'lane_count': 3, 'ramp_lanes': 0,
                                          'target_selection': 'host_range',
                                          'target_range_m': 30.0})
    try:
        msg = _objects(1.0, GOOD_SCENE + [(9, 300.0, 1.8, 20.0, 1)])
        msg.objects[2].is_host = True  # id 3 at s = 80: ids 1 (100) and 2 (60) are in range
        node.node.objects_callback(msg)
        (out,) = node.take()
        assert sorted(neighbour_ids(out)) == [1, 2]
        assert neighbour_ids(out)[2]['right_preceding'] == 3  # the host is still traffic
    finally:
        node.close()


def test_diagnostics_levels_say_what_went_wrong(adapter, estimator, model_path):
    adapter.node.stage.gate.reset()
    adapter.node.diagnostics.status()  # start a new period
    adapter.node.objects_callback(_objects(1.0, GOOD_SCENE + [(7, math.nan, 1.8, 20.0, 1)]))
    adapter.take()
    status = adapter.node.diagnostics.status()
    assert status.level == DiagnosticStatus.WARN and 'non-finite' in status.message
    assert adapter.node.diagnostics.status().level == DiagnosticStatus.OK  # the next period
    estimator.node.diagnostics.budget_ms = 0.0  # every cycle is past a zero budget
    estimator.node.stage.gate.reset()
    estimator.node.neighbourhoods_callback(_neighbourhoods(1.0, _follow_rows(0)))
    estimator.take()
    status = estimator.node.diagnostics.status()
    assert status.level == DiagnosticStatus.WARN and 'budget' in status.message
    strict = InProcess(LaneChangePredictorNode, 72, {'model_path': model_path,
                                                     'max_pending_frames': 1})
    try:
        for k in range(3):
            strict.node.neighbourhoods_callback(_neighbourhoods(1.0 + 0.1 * k, _follow_rows(k)))
        status = strict.node.diagnostics.status()
        assert status.level == DiagnosticStatus.WARN and 'without characteristics' in \
            status.message
    finally:
        strict.close()


def test_markers_only_for_subscribers_at_their_rate_and_on_the_lane(model_path):
    node = InProcess(LaneChangePredictorNode, 73, {'model_path': model_path,
                                                   'min_history_steps': 1,
                                                   'marker_rate_hz': 2.0, 'lane_width_m': 3.5})
    try:
        markers = node.node.output.markers
        markers.get_subscription_count = lambda: 0
        for k in range(5):
            node.node.characteristics_callback(_chars(1.0 + 0.1 * k, [1, 2, 3]))
            node.node.neighbourhoods_callback(_neighbourhoods(1.0 + 0.1 * k, _follow_rows(k)))
        assert node.take('_markers') == [] and len(node.take()) == 5  # nobody listens
        markers.get_subscription_count = lambda: 1
        for k in range(5, 25):
            node.node.characteristics_callback(_chars(1.0 + 0.1 * k, [1, 2, 3]))
            node.node.neighbourhoods_callback(_neighbourhoods(1.0 + 0.1 * k, _follow_rows(k)))
        sent = node.take('_markers')
        assert len(sent) == 4  # 2 s of input at 2 Hz
        arrows = {m.id: m for m in sent[-1].markers if m.action == m.ADD}
        assert sorted(arrows) == [1, 2, 3]
        # target lane 2 of 3.5 m lanes, offset 0: 1.5 lanes from the left edge, ROS y left
        assert all(abs(m.pose.position.y + 1.5 * 3.5) < 1e-9 for m in arrows.values())
        assert _stamps([m.markers[0] for m in sent]) == [1.5, 2.0, 2.5, 3.0]
        assert arrows[1].pose.position.x == 100.0 + 2.0 * 20  # target 1's s at 3.0 s
    finally:
        node.close()


def test_event_warnings_are_throttled_per_node_and_stage_here():
    """An event every frame logs once per throttle period and stage, quiet frames not at all."""
    class Logger:

        def __init__(self) -> None:
            self.lines: list[str] = []

        def warning(self, line: str, **_) -> None:
            self.lines.append(line)

    class QuietNode:

        def __init__(self) -> None:
            self.logger = Logger()

        def get_logger(self) -> Logger:
            return self.logger

    node, events = QuietNode(), Events()
    events.drop('objects off the road', 2)
    for _ in range(50):
        warn_events(node, 'pipeline', events)
        warn_events(node, 'pipeline', Events())
    warn_events(node, 'estimator', events)
    assert node.logger.lines == ['pipeline: dropped objects off the road: 2',
                                 'estimator: dropped objects off the road: 2']


def test_regime_detection_is_a_parameter_of_the_estimator_node():
    """regime_steps reaches the estimator (default 3, 0 = off); out of range refuses the start."""
    node = InProcess(Estimator, 74, {'regime_steps': 0})
    try:
        assert node.node.stage.settings.config.regime_steps == 0
    finally:
        node.close()
    default = InProcess(Estimator, 75)
    try:
        assert default.node.stage.settings.config.regime_steps == 3
    finally:
        default.close()
    context = Context()
    rclpy.init(context=context, domain_id=76)
    try:
        with pytest.raises(Exception, match='regime_steps'):
            Estimator(context=context, parameter_overrides=[Parameter('regime_steps', value=11)])
    finally:
        rclpy.try_shutdown(context=context)
