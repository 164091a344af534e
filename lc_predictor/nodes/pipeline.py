"""
pipeline: the fused node, tracker objects in, lane-change predictions out, in one callback.

Subscribes ``tracked_objects`` and, with a ``lane_map_file``, ``map_objects`` (projected onto
the road first), as the ``tracker_adapter`` does; each message is converted and handed to
:class:`lc_predictor.stages.PipelineStage` (adapter, estimator and predictor stages behind one
time gate, no topics between them; with ``resample_input`` the adapter brings any input rate
to the 0.1 s grid) and the predictions of every grid frame are published on
``lane_change_predictions``, stamped with the frame's time. ``neighbourhoods`` and
``driving_characteristics`` are published only while someone subscribes,
``lane_change_markers`` only then and at most ``marker_rate_hz``. Parameters are the three
nodes' under ``adapter.``, ``estimator.`` and ``predictor.``, plus ``marker_rate_hz``,
``lane_map_file`` and ``resample_input``; ``/diagnostics`` has one status (WARN past the
frame-period budget or when anything was dropped).
"""

from __future__ import annotations

from dataclasses import replace
import sys
import time

from lc_predictor.nodes.common import (NodeDiagnostics, OUTPUT_QOS, overridable, run_node,
                                       SENSOR_QOS, warn_events)
from lc_predictor.nodes.conversions import characteristics_to_msg, neighbourhoods_to_msg
from lc_predictor.nodes.predictor import PredictionPublisher
from lc_predictor.nodes.settings import (declare_adapter, declare_estimator, declare_input,
                                         declare_marker_rate, declare_predictor)
from lc_predictor.nodes.tracker_adapter import frame_header, TrackerInput
from lc_predictor.stages import Events, PipelineStage
from lc_predictor.traffic.tracked_objects import ObjectFrame
from lc_predictor_msgs.msg import (DrivingCharacteristicsArray, MapObjectArray,
                                   NeighbourhoodArray, TrackedObjectArray)
from rclpy.node import Node
from std_msgs.msg import Header


class FusedPipeline(Node):
    """All three stages in one node and one callback."""

    def __init__(self, **kwargs) -> None:
        """Declare the parameters, load the model, create the stages and the topics."""
        super().__init__('pipeline', **kwargs)
        adapter = declare_adapter(self, 'adapter.')
        estimator = declare_estimator(self, 'estimator.')
        predictor, prediction = declare_predictor(self, 'predictor.')
        inputs = declare_input(self, adapter.geometry.lane_width_m)
        self.stage = PipelineStage(predictor, adapter, estimator, prediction)
        self.diagnostics = NodeDiagnostics(self, 'pipeline')
        self.input = TrackerInput(self, self.diagnostics, inputs, adapter.geometry.lane_width_m)
        self.stage.adapter.resampler = self.input.resampler
        self.output = PredictionPublisher(self, declare_marker_rate(self),
                                          adapter.geometry.lane_width_m)
        self._publisher, self._markers = self.output.predictions, self.output.markers
        self._neighbourhoods = self.create_publisher(
            NeighbourhoodArray, 'neighbourhoods', OUTPUT_QOS,
            qos_overriding_options=overridable())
        self._characteristics = self.create_publisher(
            DrivingCharacteristicsArray, 'driving_characteristics', OUTPUT_QOS,
            qos_overriding_options=overridable())
        self._subscription = self.create_subscription(  # raw: read into arrays directly
            TrackedObjectArray, 'tracked_objects', self.objects_callback, SENSOR_QOS,
            qos_overriding_options=overridable(), raw=True)
        if inputs.road is not None:
            self._map_subscription = self.create_subscription(
                MapObjectArray, 'map_objects', self.map_objects_callback, SENSOR_QOS,
                qos_overriding_options=overridable())

    def objects_callback(self, msg: TrackedObjectArray | bytes) -> None:
        """Run the pipeline on one road-frame message (or its serialized form) and publish."""
        self.input.on_objects(msg, self._run)

    def map_objects_callback(self, msg: MapObjectArray) -> None:
        """Project one map-frame message onto the road, run the pipeline and publish."""
        self.input.on_map_objects(msg, self._run)

    def _run(self, objects: ObjectFrame, header: Header, start: float, events: Events) -> None:
        """Step the pipeline and publish every frame it completed, stamped with its time."""
        result = self.stage.step(objects, self.input.stamp_s(header), header)
        for out in result.outputs:
            tag = frame_header(out.time_s, out.tag)
            self.output.publish(replace(out.predictor, tag=tag))
            if self._neighbourhoods.get_subscription_count() > 0:
                self._neighbourhoods.publish(
                    neighbourhoods_to_msg(out.adapter.neighbourhoods, tag))
            if out.estimator is not None and self._characteristics.get_subscription_count() > 0:
                self._characteristics.publish(characteristics_to_msg(
                    out.estimator.vehicle_ids, out.estimator.message_values(), tag))
        self.stage.finish()  # the estimator's fit and younger LSTM windows, after publishing
        self.input.account(events.merge(result.events))
        warn_events(self, 'pipeline', events)
        self.diagnostics.values.update(frames_predicted=self.output.published,
                                       vehicles_tracked=len(self.stage.predictor.streams),
                                       estimator_resets=self.stage.estimator.resets)
        self.diagnostics.cycle(time.perf_counter() - start, events)


def main(args: list[str] | None = None) -> int:
    """Run the fused node until Ctrl-C."""
    return run_node(FusedPipeline, args)


if __name__ == '__main__':
    sys.exit(main())
