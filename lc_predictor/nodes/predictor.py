"""
predictor: neighbourhoods + driving characteristics -> P(LCL), P(LCR), P(LK) per target.

Pairs ``neighbourhoods`` and ``driving_characteristics`` by header stamp and hands complete
frames to :class:`lc_predictor.stages.PredictorStage` (each target's LSTM windows carried
forward by one step per frame, all targets in one batch). Publishes
``lane_change_predictions``, and ``lane_change_markers`` (MarkerArray for RViz and Foxglove)
when subscribed, at most ``marker_rate_hz``. ``/diagnostics`` says WARN when frames went
unpredicted.

When the model uses characteristics and none arrive for a frame (the estimator is not running
or is late), that frame is not predicted (counted) unless ``predict_without_characteristics``
is true; then predictions are published with ``characteristics_valid = false``.
"""

from __future__ import annotations

import time

from lc_predictor.nodes.common import (float_param, from_msg, INTERNAL_QOS, NodeDiagnostics,
                                       OUTPUT_QOS, overridable, run_node, warn_events)
from lc_predictor.nodes.conversions import (characteristics_from_msg, neighbourhoods_from_msg,
                                            predictions_to_msg, stamp_seconds)
from lc_predictor.nodes.markers import marker_array, MarkerRate
from lc_predictor.nodes.settings import declare_marker_rate, declare_predictor
from lc_predictor.stages import (from_message_values, PredictorOutput, PredictorStage,
                                 StageResult)
from lc_predictor.stages.defaults import LANE_WIDTH_M
from lc_predictor_msgs.msg import (DrivingCharacteristicsArray, LaneChangePrediction,
                                   LaneChangePredictionArray, NeighbourhoodArray)
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray


class PredictionPublisher:
    """Predictions and (when subscribed, rate-limited) markers of a node; shared by two nodes."""

    def __init__(self, node: Node, marker_rate_hz: float, lane_width_m: float) -> None:
        """Create both publishers (reliable, volatile, depth 1; QoS overridable)."""
        self.predictions = node.create_publisher(LaneChangePredictionArray,
                                                 'lane_change_predictions', OUTPUT_QOS,
                                                 qos_overriding_options=overridable())
        self.markers = node.create_publisher(MarkerArray, 'lane_change_markers', OUTPUT_QOS,
                                             qos_overriding_options=overridable())
        self._rate = MarkerRate(marker_rate_hz)
        self._lane_width_m = lane_width_m
        self._entries: list[LaneChangePrediction] = []  # reused: rclpy serialises at publish
        self.published = 0

    def publish(self, out: PredictorOutput) -> None:
        """Publish one frame's predictions, and its markers when due and subscribed."""
        self.predictions.publish(predictions_to_msg(
            out.vehicle_ids.tolist(), out.probabilities, out.history_length,
            out.characteristics_valid, out.tag, horizon_s=out.horizon_s,
            current_lane=out.current_lane, target_lane=out.target_lane, ttlc_s=out.ttlc_s,
            ttlc_spread_s=out.ttlc_spread_s, maneuver=out.maneuver, reuse=self._entries))
        self.published += 1
        if self.markers.get_subscription_count() > 0 and self._rate.due(out.time_s):
            self.markers.publish(marker_array(out, out.tag, self._lane_width_m))


class LaneChangePredictorNode(Node):
    """Run the lane-change LSTM for all targets of each frame."""

    def __init__(self, **kwargs) -> None:
        """Declare the parameters, load the model, create the stage and the topics."""
        super().__init__('predictor', **kwargs)
        predictor, settings = declare_predictor(self)
        self.stage = PredictorStage(predictor, settings)
        self.output = PredictionPublisher(
            self, declare_marker_rate(self),
            float_param(self, 'lane_width_m', LANE_WIDTH_M, 1.5, 6.0,
                        "lane width of the marker positions, as the adapter's (m)"))
        self._publisher, self._markers = self.output.predictions, self.output.markers
        self.create_subscription(NeighbourhoodArray, 'neighbourhoods',
                                 self.neighbourhoods_callback, INTERNAL_QOS,
                                 qos_overriding_options=overridable())
        self.create_subscription(DrivingCharacteristicsArray, 'driving_characteristics',
                                 self.characteristics_callback, INTERNAL_QOS,
                                 qos_overriding_options=overridable())
        self.diagnostics = NodeDiagnostics(self, 'predictor')

    def neighbourhoods_callback(self, msg: NeighbourhoodArray) -> None:
        """Store the frame; predict it if it is complete."""
        start = time.perf_counter()
        nbh = from_msg(self, self.diagnostics, neighbourhoods_from_msg, msg, 'neighbourhoods')
        if nbh is None:
            return
        self._publish(self.stage.receive_neighbourhoods(
            nbh, stamp_seconds(msg.header), msg.header), start)

    def characteristics_callback(self, msg: DrivingCharacteristicsArray) -> None:
        """Store the characteristics of a frame; predict the frame if it is complete."""
        start = time.perf_counter()
        ids, values = characteristics_from_msg(msg)
        self._publish(self.stage.receive_characteristics(
            ids, from_message_values(values), stamp_seconds(msg.header)), start)

    def _publish(self, result: StageResult, start: float) -> None:
        for out in result.outputs:
            self.output.publish(out)
        self.stage.finish()  # the younger windows' LSTM steps, after the predictions are out
        warn_events(self, 'predictor', result.events)
        self.diagnostics.values.update(frames_predicted=self.output.published,
                                       vehicles_tracked=len(self.stage.streams))
        if result.outputs:
            self.diagnostics.cycle(time.perf_counter() - start, result.events)
        else:
            self.diagnostics.count(result.events)


def main(args: list[str] | None = None) -> int:
    """Run the predictor until Ctrl-C."""
    return run_node(LaneChangePredictorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
