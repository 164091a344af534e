"""
pipeline: the fused node, tracker objects in, lane-change predictions out, in one callback.

One subscription to ``tracked_objects``; each message is converted and handed to
:class:`lc_predictor.stages.PipelineStage` (adapter, estimator and predictor stages behind one
time gate, no topics between them) and the predictions are published on
``lane_change_predictions``. ``neighbourhoods`` and ``driving_characteristics`` are published
only while someone subscribes, ``lane_change_markers`` only then and at most ``marker_rate_hz``.
Parameters are the three nodes' under ``adapter.``, ``estimator.`` and ``predictor.``, plus
``marker_rate_hz``; ``/diagnostics`` has one status (WARN past the frame-period budget or when
anything was dropped).
"""

from __future__ import annotations

import sys
import time

from lc_predictor.nodes.common import (from_msg, NodeDiagnostics, OUTPUT_QOS, overridable,
                                       run_node, SENSOR_QOS, warn_events)
from lc_predictor.nodes.conversions import (characteristics_to_msg, neighbourhoods_to_msg,
                                            objects_from_msg, stamp_seconds)
from lc_predictor.nodes.predictor import PredictionPublisher
from lc_predictor.nodes.settings import (declare_adapter, declare_estimator, declare_marker_rate,
                                         declare_predictor)
from lc_predictor.stages import PipelineStage
from lc_predictor_msgs.msg import (DrivingCharacteristicsArray, NeighbourhoodArray,
                                   TrackedObjectArray)
from rclpy.node import Node


class FusedPipeline(Node):
    """All three stages in one node and one callback."""

    def __init__(self, **kwargs) -> None:
        """Declare the parameters, load the model, create the stages and the topics."""
        super().__init__('pipeline', **kwargs)
        adapter = declare_adapter(self, 'adapter.')
        estimator = declare_estimator(self, 'estimator.')
        predictor, prediction = declare_predictor(self, 'predictor.')
        self.stage = PipelineStage(predictor, adapter, estimator, prediction)
        self.output = PredictionPublisher(self, declare_marker_rate(self),
                                          adapter.geometry.lane_width_m)
        self._publisher, self._markers = self.output.predictions, self.output.markers
        self._neighbourhoods = self.create_publisher(
            NeighbourhoodArray, 'neighbourhoods', OUTPUT_QOS,
            qos_overriding_options=overridable())
        self._characteristics = self.create_publisher(
            DrivingCharacteristicsArray, 'driving_characteristics', OUTPUT_QOS,
            qos_overriding_options=overridable())
        self._subscription = self.create_subscription(
            TrackedObjectArray, 'tracked_objects', self.objects_callback, SENSOR_QOS,
            qos_overriding_options=overridable())
        self.diagnostics = NodeDiagnostics(self, 'pipeline')

    def objects_callback(self, msg: TrackedObjectArray) -> None:
        """Run the pipeline on one message and publish what it produced."""
        start = time.perf_counter()
        objects = from_msg(self, self.diagnostics, objects_from_msg, msg, 'tracker')
        if objects is None:
            return
        result = self.stage.step(objects, stamp_seconds(msg.header), msg.header)
        for out in result.outputs:
            self.output.publish(out.predictor)
            if self._neighbourhoods.get_subscription_count() > 0:
                self._neighbourhoods.publish(
                    neighbourhoods_to_msg(out.adapter.neighbourhoods, out.tag))
            if out.estimator is not None and self._characteristics.get_subscription_count() > 0:
                self._characteristics.publish(characteristics_to_msg(
                    out.estimator.vehicle_ids, out.estimator.message_values(), out.tag))
        warn_events(self, 'pipeline', result.events)
        self.diagnostics.values.update(frames_predicted=self.output.published,
                                       vehicles_tracked=len(self.stage.predictor.history),
                                       estimator_resets=self.stage.estimator.resets)
        self.diagnostics.cycle(time.perf_counter() - start, result.events)


def main(args: list[str] | None = None) -> int:
    """Run the fused node until Ctrl-C."""
    return run_node(FusedPipeline, sys.argv if args is None else args)


if __name__ == '__main__':
    sys.exit(main())
