"""
pipeline: tracker adapter, estimator and predictor in one process.

For deployment without inter-process DDS hops, and for tests. The three nodes keep their own
names, parameters and topics, so the same params YAML and remappings apply.

The executor is single-threaded by default. Python runs one thread at a time (the GIL), so
rclpy's MultiThreadedExecutor cannot overlap the three nodes' work, and its overhead made things
worse: with 100 vehicles at 10 Hz (tools/bench_nodes.py, one run, same machine) end-to-end p99
was 97 ms with no dropped frame on one thread against 5.7 s and 102 of 300 frames dropped on
three. ``--threads N`` (N > 1) selects the multi-threaded executor.
"""

from __future__ import annotations

import argparse
import sys

from lc_predictor.nodes.common import run_nodes
from lc_predictor.nodes.estimator import Estimator
from lc_predictor.nodes.predictor import LaneChangePredictorNode
from lc_predictor.nodes.tracker_adapter import TrackerAdapter
from rclpy.utilities import remove_ros_args


def main(args: list[str] | None = None) -> int:
    """Run the three nodes in this process until Ctrl-C."""
    argv = sys.argv if args is None else args
    parser = argparse.ArgumentParser(prog='pipeline', description=__doc__.split('\n\n')[0])
    parser.add_argument('--threads', type=int, default=1,
                        help='executor threads: 1 = single-threaded (default), more = '
                             'multi-threaded executor')
    options = parser.parse_args(remove_ros_args(argv)[1:])
    if options.threads < 1:
        parser.error('--threads must be >= 1')
    return run_nodes([TrackerAdapter, Estimator, LaneChangePredictorNode], argv,
                     options.threads)


if __name__ == '__main__':
    sys.exit(main())
