"""
pipeline: tracker adapter, estimator and predictor in one process (multi-threaded executor).

For deployment without inter-process DDS hops, and for tests. The three nodes keep their own
names, parameters and topics, so the same params YAML and remappings apply.
"""

from __future__ import annotations

import sys

from lc_predictor.nodes.common import run_nodes
from lc_predictor.nodes.estimator import Estimator
from lc_predictor.nodes.predictor import LaneChangePredictorNode
from lc_predictor.nodes.tracker_adapter import TrackerAdapter


def main(args: list[str] | None = None) -> int:
    """Run the three nodes on one multi-threaded executor until Ctrl-C."""
    return run_nodes([TrackerAdapter, Estimator, LaneChangePredictorNode], args)


if __name__ == '__main__':
    sys.exit(main())
