"""Node executables in their own processes: messages round-trip, bad parameters, clean exit."""

from lc_predictor.nodes.conversions import neighbourhoods_from_msg
from lc_predictor.nodes.launcher import NodeProcess
from lc_predictor.traffic.neighbourhood import TARGET
from lc_predictor_msgs.msg import NeighbourhoodArray, TrackedObject, TrackedObjectArray
import pytest
from rclpy.qos import QoSProfile, ReliabilityPolicy
from ros_helpers import BASE_DOMAIN, neighbour_ids, RosGraph

pytestmark = pytest.mark.ros


def _objects(stamp_s: int) -> TrackedObjectArray:
    msg = TrackedObjectArray()
    msg.header.stamp.sec = stamp_s
    msg.header.frame_id = 'road'
    # lane 1: ids 1 (s=100) and 2 (s=60); lane 2 (right of it): id 3 (s=80), lane unknown -> d
    for vid, s, d, lane in ((1, 100.0, 1.8, 1), (2, 60.0, 1.8, 1), (3, 80.0, 5.5, 0)):
        msg.objects.append(TrackedObject(id=vid, s=s, d=d, longitudinal_velocity=20.0,
                                         length=4.5, width=1.8, lane_index=lane))
    return msg


@pytest.fixture
def graph():
    g = RosGraph(BASE_DOMAIN + 1)
    yield g
    g.close()


def test_tracker_adapter_round_trip_between_processes(graph):
    received = []
    graph.node.create_subscription(NeighbourhoodArray, 'neighbourhoods', received.append,
                                   QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    publisher = graph.node.create_publisher(TrackedObjectArray, 'tracked_objects', 10)
    with NodeProcess('tracker_adapter', domain_id=BASE_DOMAIN + 1,
                     ros_args=['-p', 'lane_count:=2', '-p', 'ramp_lanes:=0']) as adapter:
        assert graph.spin_until(lambda: publisher.get_subscription_count() > 0, 20.0)
        stamp = 1
        while not received and stamp < 60:
            publisher.publish(_objects(stamp))
            graph.spin_until(lambda: bool(received), 0.5)
            stamp += 1
        assert adapter.stop() == 0
        _, stderr = adapter.output()
    assert received, 'no NeighbourhoodArray received'
    msg = received[0]
    assert msg.header.frame_id == 'road'
    by_id = neighbour_ids(msg)
    assert sorted(by_id) == [1, 2, 3]
    n2 = by_id[2]
    assert n2['old_preceding'] == 1 and n2['old_following'] == -1
    assert n2['right_preceding'] == 3
    nbh = neighbourhoods_from_msg(msg)
    row = {int(t): i for i, t in enumerate(nbh.target_id)}
    assert not nbh.left_lane_exists[row[2]] and nbh.right_lane_exists[row[2]]
    assert nbh.lane[row[3], TARGET] == 2  # derived from d = 5.5 m with 3.66 m lanes
    assert by_id[3]['left_preceding'] == 1 and by_id[3]['left_following'] == 2
    assert 'Traceback' not in stderr


def test_out_of_range_parameter_is_refused_with_its_range():
    process = NodeProcess('tracker_adapter', domain_id=BASE_DOMAIN + 2,
                          ros_args=['-p', 'lane_width_m:=9.0'])
    rc = process.wait(30.0)
    _, stderr = process.output()
    assert rc == 2
    assert 'lane_width_m' in stderr and '6.0' in stderr
    assert 'Traceback' not in stderr


def test_replay_gives_up_when_nothing_answers():
    import time

    from lc_predictor.demo import DEFAULT_BAG
    started = time.monotonic()
    process = NodeProcess('replay', [str(DEFAULT_BAG), '--rate', '0', '--topics',
                                     '/tracked_objects', '--wait-for', '/lane_change_predictions',
                                     '--subscriber-timeout', '1', '--settle', '0'],
                          domain_id=BASE_DOMAIN + 3)
    rc = process.wait(120.0)
    _, stderr = process.output()
    assert rc == 1
    assert 'no answer on /lane_change_predictions' in stderr
    assert 'Traceback' not in stderr
    assert time.monotonic() - started < 60.0  # not 400 frames x the wait timeout
