"""
recorder: write topics of the ROS graph to an MCAP rosbag2 bag (``ros2 bag record`` stand-in).

Messages are stored as received (serialised CDR). The log time of a stamped message is its header
stamp, so recorded predictions line up with the replayed input; unstamped messages use the node
clock (``use_sim_time`` honoured). Stops on Ctrl-C, after ``--duration`` or after ``--idle``
seconds without a message, and always closes the bag cleanly.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

from lc_predictor.bag.errors import BagError
from lc_predictor.bag.msg_types import typestore
from lc_predictor.nodes.bag_tools import message_class
from lc_predictor.nodes.common import stamp_to_ns
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.rosbag2 import StoragePlugin, Writer

DEFAULT_TOPICS = (
    '/lane_change_predictions:lc_predictor_msgs/msg/LaneChangePredictionArray',
    '/driving_characteristics:lc_predictor_msgs/msg/DrivingCharacteristicsArray',
)


class Recorder(Node):
    """Subscribe to topics and write every message to a bag."""

    def __init__(self, writer: Writer, topics: list[tuple[str, str]],
                 durability: DurabilityPolicy = DurabilityPolicy.VOLATILE) -> None:
        """Subscribe (reliable, deep queue, the given durability) to each (topic, type)."""
        super().__init__('recorder')
        self._writer = writer
        self.count = 0
        self.last_message = time.monotonic()
        # volatile (default) matches every publisher; transient-local also receives what was
        # published just before this reader matched, but only from transient-local publishers.
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                         durability=durability)
        store = typestore()
        for topic, msgtype in topics:
            cls = message_class(msgtype)
            connection = writer.add_connection(topic, msgtype, typestore=store)
            self.create_subscription(
                cls, topic, lambda raw, c=connection, k=cls: self._write(c, k, raw), qos,
                raw=True)

    def _write(self, connection, cls: type, raw: bytes) -> None:
        stamp = None
        if hasattr(cls, 'header') or 'header' in getattr(cls, '_fields_and_field_types', {}):
            stamp = stamp_to_ns(deserialize_message(raw, cls).header.stamp)
        if stamp is None:
            stamp = self.get_clock().now().nanoseconds
        self._writer.write(connection, stamp, raw)
        self.count += 1
        self.last_message = time.monotonic()


def parse_topics(items: list[str]) -> list[tuple[str, str]]:
    """Parse 'topic:package/msg/Type' items."""
    topics = []
    for item in items:
        topic, sep, msgtype = item.partition(':')
        if not sep or not topic.startswith('/') or msgtype.count('/') != 2:
            raise ValueError(f'topic {item!r} must look like /name:package/msg/Type')
        topics.append((topic, msgtype))
    return topics


def _record(node: Recorder, duration_s: float, idle_s: float) -> None:
    """Spin until shutdown, the duration, or idle_s without a message after the first one."""
    start = time.monotonic()
    while rclpy.ok():
        rclpy.spin_once(node, timeout_sec=0.1)
        now = time.monotonic()
        if duration_s and now - start >= duration_s:
            return
        if idle_s and node.count and now - node.last_message >= idle_s:
            return


def main(argv: list[str] | None = None) -> int:
    """Record until Ctrl-C, --duration or --idle; exit 1 with a one-line error on bad input."""
    argv = sys.argv if argv is None else argv
    parser = argparse.ArgumentParser(prog='recorder', description=__doc__.split('\n\n')[0])
    parser.add_argument('output', help='bag folder to create (must not exist)')
    parser.add_argument('--topics', nargs='*', default=list(DEFAULT_TOPICS),
                        help='topic:package/msg/Type items (default: predictions and '
                             'characteristics)')
    parser.add_argument('--durability', choices=('transient_local', 'volatile'),
                        default='volatile',
                        help='subscription durability: volatile (default, matches any '
                             'publisher, as the lc_predictor outputs) or transient_local '
                             '(also the history of transient-local publishers)')
    parser.add_argument('--duration', type=float, default=0.0, help='stop after seconds')
    parser.add_argument('--idle', type=float, default=0.0,
                        help='stop after this many seconds without a message (after the first)')
    args = parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    output = Path(args.output)
    try:
        topics = parse_topics(args.topics)
        if output.exists():
            raise BagError(f'{output}: already exists; choose a new bag folder')
    except (ValueError, BagError) as err:
        print(f'recorder: error: {err}', file=sys.stderr)
        return 1
    rclpy.init(args=argv)
    node = None
    try:
        with Writer(output, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            durability = (DurabilityPolicy.TRANSIENT_LOCAL if args.durability == 'transient_local'
                          else DurabilityPolicy.VOLATILE)
            node = Recorder(writer, topics, durability)
            # Ctrl-C must end the loop inside the with block: rosbags aborts a bag (no
            # metadata.yaml) when the block is left by an exception.
            try:
                _record(node, args.duration, args.idle)
            except (KeyboardInterrupt, ExternalShutdownException):
                pass
    except ValueError as err:
        print(f'recorder: error: {err}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            print(f'recorder: {node.count} messages written to {output}', file=sys.stderr)
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
