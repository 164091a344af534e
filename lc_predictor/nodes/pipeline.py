"""
pipeline: tracker adapter, estimator and predictor in one process (multi-threaded executor).

For deployment without inter-process DDS hops, and for tests. The three nodes keep their own
names, parameters and topics, so the same params YAML and remappings apply.
"""

from __future__ import annotations

import sys

from lc_predictor.nodes.estimator import Estimator
from lc_predictor.nodes.predictor import LaneChangePredictorNode
from lc_predictor.nodes.tracker_adapter import TrackerAdapter
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor


def main(args: list[str] | None = None) -> int:
    """Run the three nodes until Ctrl-C; exit 2 with one line for a bad parameter."""
    rclpy.init(args=args)
    nodes = []
    # Each node's callbacks are mutually exclusive within the node (its default group), and the
    # three nodes run in parallel on the executor's threads, like three processes would.
    executor = MultiThreadedExecutor(num_threads=3)
    try:
        for factory in (TrackerAdapter, Estimator, LaneChangePredictorNode):
            nodes.append(factory())
            executor.add_node(nodes[-1])
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, ParameterException) as err:
        print(f'error: {err}', file=sys.stderr)
        return 2
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
