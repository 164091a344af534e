"""
``replay --rate 0 --wait-for``: flow control for any stamps of the input, not only the 0.1 s grid.

The pacer (no ROS) on 10 Hz on the grid, 20 Hz jittered, a first message whose grid frame is
never completed, stray stamps ahead and behind, a stream that restarts earlier and a graph that
stops answering; the header stamp read from the CDR bytes; and the replay process playing a
20 Hz jittered map-frame bag into the fused node at its default best-effort input QoS (keep
last 10): every grid frame answered once, the core's predictions, no wait given up. The replay
before this pacing waited for an answer stamped with each message's own stamp, which a
resampling node never sends off the grid: with ``--wait-topic-input /map_objects`` it gave up
after 10 messages (exit 1); without it (the default input topic was ``/tracked_objects``) it
did not wait at all and the node's input queue lost frames (checked by hand on this test).
"""

from __future__ import annotations

from lc_predictor.bag.pacing import AnswerPacer, header_stamp_ns
import numpy as np
import pytest

MS = 1_000_000
GRID = 100 * MS


class FakeNode:
    """A resampling node: answers grid frame k once a message stamped >= k x 0.1 s arrived."""

    def __init__(self, reach_ns: int = 50 * MS) -> None:
        """Start before any message."""
        self.next_k: int | None = None
        self.newest: int | None = None
        self.reach_ns = reach_ns

    def take(self, stamp_ns: int, stray: bool = False) -> list[int]:
        """Return the answer stamps of one message (a stray one is dropped)."""
        if stray:
            return []
        if self.next_k is None:
            self.next_k = -(-(stamp_ns - self.reach_ns) // GRID)
        self.newest = stamp_ns if self.newest is None else max(self.newest, stamp_ns)
        out = []
        while self.next_k * GRID <= self.newest:
            out.append(self.next_k * GRID)
            self.next_k += 1
        return out


def _play(stamps: list[int], window: int = 2, strays: frozenset = frozenset()
          ) -> tuple[AnswerPacer, int, int]:
    """
    Play stamps through pacer and fake node; the node answers each message before the next.

    A wait that is still needed when the next message is due would time out (give_up).
    Return the pacer, the waits given up on and the messages that were waited for.
    """
    pacer, node = AnswerPacer(window=window), FakeNode()
    waited = 0
    for i, stamp in enumerate(stamps):
        while pacer.must_wait():
            pacer.give_up()
        waited += pacer.published(stamp) is not None
        for answer in node.take(stamp, stray=i in strays):
            pacer.answered(answer)
    gave_up = pacer.missed
    while pacer.must_wait(final=True):
        pacer.give_up()
    return pacer, gave_up, waited


def test_on_grid_10hz_waits_for_each_frame():
    pacer = AnswerPacer(window=1)
    assert pacer.published(3 * GRID) == 3 * GRID
    assert pacer.must_wait()
    pacer.answered(3 * GRID)
    assert not pacer.must_wait(final=True)
    assert pacer.published(4 * GRID) == 4 * GRID
    pacer.answered(3 * GRID)  # an older answer does not release the newer message
    assert pacer.must_wait()


def test_20hz_jittered_with_drops_never_gives_up():
    rng = np.random.default_rng(0)
    nominal = 10_000 * MS + 50 * MS * np.arange(400)
    stamps = (nominal + rng.integers(-20 * MS, 20 * MS, nominal.size))[rng.random(400) > 0.02]
    pacer, gave_up, waited = _play([int(s) for s in stamps])
    assert gave_up == 0 and pacer.missed == 0
    assert 180 <= waited <= 200  # one message per new grid frame (200 frames, 2 % dropped)
    # the old rule (an answer stamped with the message's own stamp) is never met off the grid
    assert sum(s % GRID == 0 for s in stamps) == 0


def test_a_message_without_any_answer_costs_no_wait_when_the_next_is_answered():
    # first message 0.16 s after a grid time (beyond the node's 0.05 s reach): frame 0.1 is
    # never answered; a stray stamp 3 s ahead is dropped by the node
    stamps = [160 * MS, 210 * MS, 260 * MS, 3_300 * MS, 310 * MS, 360 * MS, 410 * MS]
    pacer, gave_up, _ = _play(stamps, strays=frozenset({3}))
    assert gave_up == 0 and pacer.missed == 0
    # with a window of 1 each of them is a wait that times out (counted as missed)
    pacer, gave_up, _ = _play(stamps, window=1, strays=frozenset({3}))
    assert gave_up == 2


def test_a_stamp_behind_is_not_waited_for_and_a_restart_is_followed():
    pacer = AnswerPacer()
    pacer.published(50_000 * MS)
    pacer.answered(50_000 * MS)
    assert pacer.published(47_000 * MS) is None  # 3 s behind: late, dropped by the node
    assert pacer.published(50_100 * MS) == 50_100 * MS
    pacer.answered(50_100 * MS)
    assert pacer.published(10_000 * MS) is None
    assert pacer.published(10_100 * MS) == 10_100 * MS  # twice in a row: a new stream
    assert pacer.restarts == 1


def test_period_one_ns_waits_for_the_inputs_own_stamp():
    pacer = AnswerPacer(period_ns=1, window=1)
    assert pacer.published(123_456_789) == 123_456_789
    pacer.answered(100 * MS)
    assert pacer.must_wait()
    pacer.answered(123_456_789)
    assert not pacer.must_wait()


def test_refuses_an_empty_window():
    with pytest.raises(ValueError, match='window >= 1'):
        AnswerPacer(window=0)


def test_the_paced_input_topic_is_one_that_is_played():
    from lc_predictor.nodes.replay import input_topic
    assert input_topic('', {'/map_objects'}) == '/map_objects'
    assert input_topic('', {'/map_objects', '/lane_change_labels'}) == '/map_objects'
    assert input_topic('', {'/tracked_objects', '/lane_change_labels'}) == '/tracked_objects'
    assert input_topic('/a', {'/a', '/b'}) == '/a'
    with pytest.raises(ValueError, match='/tracked_objects is not one of the played topics'):
        input_topic('/tracked_objects', {'/map_objects'})
    with pytest.raises(ValueError, match='nothing would be paced'):
        input_topic('', {'/a', '/b'})


def test_header_stamp_from_cdr_bytes():
    from lc_predictor_msgs.msg import LaneChangePredictionArray, MapObject, MapObjectArray
    from rclpy.serialization import serialize_message
    msg = MapObjectArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = 1_700_000_123, 987_654_321
    msg.header.frame_id = 'map'
    msg.objects.append(MapObject(id=4, x=1.0))
    assert header_stamp_ns(serialize_message(msg)) == 1_700_000_123_987_654_321
    answer = LaneChangePredictionArray()
    answer.header.stamp.sec = 12
    assert header_stamp_ns(serialize_message(answer)) == 12_000_000_000
    big_endian = bytes([0, 0, 0, 0]) + (7).to_bytes(4, 'big') + (5).to_bytes(4, 'big')
    assert header_stamp_ns(big_endian) == 7_000_000_005
    assert header_stamp_ns(b'\x00\x01\x00\x00') is None
    assert header_stamp_ns(bytes([0, 3, 0, 0]) + bytes(8)) is None  # a parameter list


@pytest.mark.ros
def test_replay_paces_a_20hz_jittered_map_frame_bag_into_the_fused_node(tmp_path):
    from lc_predictor.bag.convert import read_bag, write_map_bag
    from lc_predictor.nodes.launcher import NodeProcess
    from lc_predictor.road import load_lane_map, RoadProjection
    from lc_predictor.road.map_stream import map_stream
    from lc_predictor_msgs.msg import LaneChangePredictionArray
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from ros_helpers import BASE_DOMAIN, RosGraph
    from test_map_input_nodes import (_core_predictions, _lane_map, _scene, GENERATIONS,
                                      POPULATION, PROBABILITY_TOLERANCE)

    map_file = tmp_path / 'lanes.yaml'
    _lane_map(map_file)
    road = RoadProjection(load_lane_map(map_file))
    stream = list(map_stream(_scene(), road, 20.0, jitter_s=0.02, drop=0.02, seed=4))
    bag = tmp_path / 'map_bag'
    assert write_map_bag(bag, stream, 'map') == len(stream)
    messages = [m for _, _, m in read_bag(bag, ['/map_objects'])]
    stamps_ns = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in messages]
    assert sum(s % GRID != 0 for s in stamps_ns) > 0.9 * len(stamps_ns)  # off the grid
    expected = _core_predictions(messages, road)
    frames = {frame for _, frame in expected}
    assert len(frames) > 40

    domain = BASE_DOMAIN + 33
    graph = RosGraph(domain)
    received: list[LaneChangePredictionArray] = []
    graph.node.create_subscription(
        LaneChangePredictionArray, 'lane_change_predictions', received.append,
        QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
    # the node's input keeps its default best-effort keep-last-10 QoS: unpaced, the ~100
    # messages would arrive within a fraction of a second and overflow it
    ros_args = ['-p', f'lane_map_file:={map_file}', '-p', 'adapter.lane_count:=3',
                '-p', 'adapter.ramp_lanes:=0', '-p', f'estimator.population:={POPULATION}',
                '-p', f'estimator.generations:={GENERATIONS}',
                '-p', 'qos_overrides./lane_change_predictions.publisher.depth:=1000']
    try:
        with NodeProcess('pipeline', domain_id=domain, ros_args=ros_args) as node:
            replay = NodeProcess('replay', [
                str(bag), '--rate', '0', '--wait-for', '/lane_change_predictions',
                '--wait-timeout', '5', '--settle', '2', '--subscriber-timeout', '60',
                '--require', '/lane_change_predictions:2'], domain_id=domain)
            rc = replay.wait(300.0)
            _, replay_err = replay.output()

            def answered() -> list[int]:
                return [round((m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
                              / GRID) for m in received]

            graph.spin_until(lambda: frames <= set(answered()), 10.0)
            assert node.stop() == 0
            _, node_err = node.output()
    finally:
        graph.close()
    assert rc == 0, replay_err
    assert f'played {len(messages)} messages' in replay_err
    assert 'got no answer' not in replay_err
    assert 'Traceback' not in node_err
    got = {(p.vehicle_id, frame): np.array([p.probability_lane_change_left,
                                            p.probability_lane_change_right,
                                            p.probability_lane_keep])
           for m, frame in zip(received, answered()) for p in m.predictions}
    assert sorted(answered()) == sorted(set(answered()))  # each grid frame answered once
    assert set(got) == set(expected)
    assert max(np.abs(got[k] - expected[k]).max() for k in expected) <= PROBABILITY_TOLERANCE
