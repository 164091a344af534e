"""
QoS that composes: every publisher of the graph is compatible with every subscription of its topic.

The graph is the fused node, the three nodes, replay and recorder (their real endpoints, read from
the node objects), a volatile planner with rclpy's default profile and a sensor-data tool. Each
pair is checked with ``rclpy.qos.qos_check_compatible``; every topic also takes QoS overrides.
"""

from lc_predictor.nodes.estimator import Estimator
from lc_predictor.nodes.pipeline import FusedPipeline
from lc_predictor.nodes.predictor import LaneChangePredictorNode
from lc_predictor.nodes.replay import REPLAY_QOS
from lc_predictor.nodes.tracker_adapter import TrackerAdapter
import pytest
import rclpy
from rclpy.context import Context
from rclpy.qos import (DurabilityPolicy, qos_check_compatible, qos_profile_sensor_data,
                       QoSCompatibility, QoSProfile, ReliabilityPolicy)
from ros_helpers import BASE_DOMAIN

pytestmark = pytest.mark.ros

TOPICS = ('/tracked_objects', '/neighbourhoods', '/driving_characteristics',
          '/lane_change_predictions', '/lane_change_markers', '/diagnostics')
PLANNER = QoSProfile(depth=10)  # rclpy's default: reliable, volatile
RECORDER = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)  # the recorder's default


@pytest.fixture(scope='module')
def nodes(tiny_model_path):
    context = Context()
    rclpy.init(context=context, domain_id=BASE_DOMAIN + 31)
    model = rclpy.parameter.Parameter('model_path', value=str(tiny_model_path))
    fused_model = rclpy.parameter.Parameter('predictor.model_path', value=str(tiny_model_path))
    built = [TrackerAdapter(context=context), Estimator(context=context),
             LaneChangePredictorNode(context=context, parameter_overrides=[model]),
             FusedPipeline(context=context, parameter_overrides=[fused_model])]
    yield built
    for node in built:
        node.destroy_node()
    rclpy.try_shutdown(context=context)


def _endpoints(nodes) -> tuple[dict, dict]:
    publishers = {topic: [] for topic in TOPICS}
    subscriptions = {topic: [] for topic in TOPICS}
    for node in nodes:
        for pub in node.publishers:
            if pub.topic_name in publishers:
                publishers[pub.topic_name].append((node.get_name(), pub.qos_profile))
        for sub in node.subscriptions:
            if sub.topic_name in subscriptions:
                subscriptions[sub.topic_name].append((node.get_name(), sub.qos_profile))
    publishers['/tracked_objects'] += [('replay', REPLAY_QOS),
                                       ('sensor driver', qos_profile_sensor_data)]
    for topic in TOPICS[1:]:
        subscriptions[topic] += [('planner', PLANNER), ('recorder', RECORDER)]
    subscriptions['/lane_change_predictions'].append(('replay', REPLAY_QOS))
    return publishers, subscriptions


def test_every_publisher_matches_every_subscription_of_its_topic(nodes):
    publishers, subscriptions = _endpoints(nodes)
    checked = 0
    for topic in TOPICS:
        assert publishers[topic] and subscriptions[topic], topic
        for pub_name, pub in publishers[topic]:
            for sub_name, sub in subscriptions[topic]:
                compatible, reason = qos_check_compatible(pub, sub)
                # a WARNING only says a policy is system_default (liveliness, deadline): unknown
                # until the middleware picks it, and not one our profiles set
                ok = compatible == QoSCompatibility.OK or (
                    compatible == QoSCompatibility.WARNING and 'system_default' in reason)
                assert ok, f'{topic}: {pub_name} -> {sub_name}: {reason}'
                checked += 1
    assert checked >= 36  # every pair of the graph above


def test_outputs_are_reliable_volatile_depth_1_and_subscriptions_match_volatile(nodes):
    publishers, subscriptions = _endpoints(nodes)
    ours = {'pipeline', 'tracker_adapter', 'estimator', 'predictor'}
    for topic in TOPICS[1:5]:
        for name, pub in publishers[topic]:
            assert (pub.reliability, pub.durability, pub.depth) == (
                ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 1), (topic, name)
    volatile = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)
    for topic in TOPICS:
        for name, sub in subscriptions[topic]:
            if name in ours:
                assert qos_check_compatible(volatile, sub)[0] != QoSCompatibility.ERROR, topic


def test_every_topic_takes_qos_overrides(nodes):
    for node in nodes:
        names = set(node._parameters)
        for pub in node.publishers:
            if pub.topic_name in TOPICS:
                assert f'qos_overrides.{pub.topic_name}.publisher.durability' in names, \
                    (node.get_name(), pub.topic_name)
        for sub in node.subscriptions:
            if sub.topic_name in TOPICS:
                assert f'qos_overrides.{sub.topic_name}.subscription.reliability' in names, \
                    (node.get_name(), sub.topic_name)
