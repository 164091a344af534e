"""
estimator: neighbourhoods -> per-vehicle IDM and MOBIL driving characteristics.

Subscribes ``neighbourhoods`` and, for every admitted frame, runs one cycle of
:class:`lc_predictor.stages.EstimatorStage` (MOBIL incentives with the IDM estimates so far,
duplicate targets dropped, resets on confirmed time jumps), publishes
``driving_characteristics`` with the input's header, and then runs the frame's fit (GA with
eTS-guided bounds over each vehicle's last 3 s), off the latency path. ``/diagnostics`` says
WARN when a cycle takes longer than a frame period.
"""

from __future__ import annotations

import time

from lc_predictor.nodes.common import (from_msg, INTERNAL_QOS, NodeDiagnostics, OUTPUT_QOS,
                                       overridable, run_node, warn_events)
from lc_predictor.nodes.conversions import (characteristics_to_msg, neighbourhoods_from_msg,
                                            stamp_seconds)
from lc_predictor.nodes.settings import declare_estimator
from lc_predictor.stages import EstimatorStage
from lc_predictor_msgs.msg import DrivingCharacteristicsArray, NeighbourhoodArray
from rclpy.node import Node


class Estimator(Node):
    """Estimate the driving characteristics of every target, one cycle per frame."""

    def __init__(self, **kwargs) -> None:
        """Declare and validate the parameters, then create the stage and the topics."""
        super().__init__('estimator', **kwargs)
        self.stage = EstimatorStage(declare_estimator(self))
        self._publisher = self.create_publisher(DrivingCharacteristicsArray,
                                                'driving_characteristics', OUTPUT_QOS,
                                                qos_overriding_options=overridable())
        self.create_subscription(NeighbourhoodArray, 'neighbourhoods',
                                 self.neighbourhoods_callback, INTERNAL_QOS,
                                 qos_overriding_options=overridable())
        self.diagnostics = NodeDiagnostics(self, 'estimator')

    def neighbourhoods_callback(self, msg: NeighbourhoodArray) -> None:
        """Run one estimation cycle per admitted frame and publish its characteristics."""
        start = time.perf_counter()
        nbh = from_msg(self, self.diagnostics, neighbourhoods_from_msg, msg, 'neighbourhoods')
        if nbh is None:
            return
        result = self.stage.step(nbh, stamp_seconds(msg.header), msg.header)
        for out in result.outputs:
            self._publisher.publish(characteristics_to_msg(out.vehicle_ids,
                                                           out.message_values(), out.tag))
        self.stage.finish()  # the fit of this frame's windows, after its output is out
        warn_events(self, 'estimator', result.events)
        self.diagnostics.values.update(vehicles_tracked=len(self.stage),
                                       resets=self.stage.resets)
        self.diagnostics.cycle(time.perf_counter() - start, result.events)


def main(args: list[str] | None = None) -> int:
    """Run the estimator until Ctrl-C."""
    return run_node(Estimator, args)


if __name__ == '__main__':
    raise SystemExit(main())
