"""
The latency floor of the benchmark: a bare rclpy relay, objects in, one prediction per object out.

Subscribes ``tracked_objects`` (TrackedObjectArray, the nodes' sensor QoS) and publishes, for every
message, a LaneChangePredictionArray with one uniform entry per object on
``lane_change_predictions`` (reliable), through the same conversions the nodes use. No model, no
state: what is left is rclpy, DDS and message conversion, which any node of this package pays.
``tools/bench_curve.py`` runs it side by side with the real nodes.

    source tools/env.sh && python tools/relay.py
"""

from __future__ import annotations

import sys

from lc_predictor.nodes.conversions import objects_from_serialized, predictions_to_msg
from lc_predictor_msgs.msg import (LaneChangePrediction, LaneChangePredictionArray,
                                   TrackedObjectArray)
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

INPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                       reliability=ReliabilityPolicy.BEST_EFFORT)
OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                        reliability=ReliabilityPolicy.RELIABLE)


class Relay(Node):
    """Answer every tracker message with one uniform prediction per object."""

    def __init__(self) -> None:
        """Create the subscription and the publisher."""
        super().__init__('relay')
        self._publisher = self.create_publisher(LaneChangePredictionArray,
                                                'lane_change_predictions', OUTPUT_QOS)
        self.create_subscription(TrackedObjectArray, 'tracked_objects', self.callback, INPUT_QOS,
                                 raw=True)  # read as the nodes read it
        self._entries: list[LaneChangePrediction] = []  # reused, as the nodes' publisher does

    def callback(self, msg: bytes) -> None:
        """Publish one entry per object with the input's header."""
        header, objects = objects_from_serialized(msg)
        ids = objects.ids
        n = ids.shape[0]
        self._publisher.publish(predictions_to_msg(
            ids, np.full((n, 3), 1.0 / 3.0), np.ones(n, dtype=np.int64),
            np.zeros(n, dtype=bool), header, reuse=self._entries))


def main(args: list[str] | None = None) -> int:
    """Spin until Ctrl-C."""
    rclpy.init(args=args)
    node = Relay()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
