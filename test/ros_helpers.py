"""Helpers for tests that talk to node processes: a private rclpy context and topic waits."""

from __future__ import annotations

import os
import time

from lc_predictor.nodes.conversions import neighbourhoods_from_msg
from lc_predictor.traffic.neighbourhood import SLOTS
from lc_predictor_msgs.msg import NeighbourhoodArray
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

# Each test module that starts nodes uses its own ROS domain so tests never see each other;
# LC_TEST_DOMAIN_BASE pins the base, so that test runs started side by side stay apart too.
BASE_DOMAIN = int(os.environ.get('LC_TEST_DOMAIN_BASE', 40 + (os.getpid() % 50)))


def neighbour_ids(msg: NeighbourhoodArray) -> dict[int, dict[str, int]]:
    """Return {target id: {slot name: vehicle id, -1 where absent}} of a NeighbourhoodArray."""
    return {row[0]: dict(zip(SLOTS, row)) for row in neighbourhoods_from_msg(msg).ids.tolist()}


class RosGraph:
    """A private rclpy context and node in the test process."""

    def __init__(self, domain_id: int) -> None:
        """Init a context on the given domain."""
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = Node('test_graph', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout_s: float) -> bool:
        """Spin until predicate() is true or the timeout passes; return predicate()."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return predicate()

    def close(self) -> None:
        """Destroy the node and shut the context down."""
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
