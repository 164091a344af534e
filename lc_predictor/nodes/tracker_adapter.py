"""
tracker_adapter: tracked objects -> seven-vehicle neighbourhoods, every frame.

Subscribes ``tracked_objects`` (TrackedObjectArray, best-effort sensor QoS) and publishes the
neighbourhood of every selected target on ``neighbourhoods`` (NeighbourhoodArray) with the
input's header. The work is :class:`lc_predictor.stages.AdapterStage`; this node converts
messages, calls it, publishes, and reports what it dropped (throttled log, ``/diagnostics``).
"""

from __future__ import annotations

import time

from lc_predictor.nodes.common import (from_msg, NodeDiagnostics, OUTPUT_QOS, overridable,
                                       run_node, SENSOR_QOS, warn_events)
from lc_predictor.nodes.conversions import neighbourhoods_to_msg, objects_from_msg, stamp_seconds
from lc_predictor.nodes.settings import declare_adapter
from lc_predictor.stages import AdapterStage
from lc_predictor_msgs.msg import NeighbourhoodArray, TrackedObjectArray
from rclpy.node import Node


class TrackerAdapter(Node):
    """Turn each tracker message into the neighbourhoods of its targets."""

    def __init__(self, **kwargs) -> None:
        """Declare the parameters, create the stage and the topics."""
        super().__init__('tracker_adapter', **kwargs)
        settings = declare_adapter(self)
        self.stage = AdapterStage(settings)
        self._publisher = self.create_publisher(NeighbourhoodArray, 'neighbourhoods',
                                                OUTPUT_QOS, qos_overriding_options=overridable())
        self._subscription = self.create_subscription(
            TrackedObjectArray, 'tracked_objects', self.objects_callback, SENSOR_QOS,
            qos_overriding_options=overridable())
        self.diagnostics = NodeDiagnostics(self, 'tracker_adapter')
        geometry = settings.geometry
        self.get_logger().info(
            f'lanes={geometry.lane_count}+{geometry.ramp_lanes} '
            f'width={geometry.lane_width_m} m, targets={settings.target_selection}')

    def objects_callback(self, msg: TrackedObjectArray) -> None:
        """Convert, run the stage and publish the neighbourhoods of what it admitted."""
        start = time.perf_counter()
        objects = from_msg(self, self.diagnostics, objects_from_msg, msg, 'tracker')
        if objects is None:
            return
        result = self.stage.step(objects, stamp_seconds(msg.header), msg.header)
        for out in result.outputs:
            self._publisher.publish(neighbourhoods_to_msg(out.neighbourhoods, out.tag))
        warn_events(self, 'tracker_adapter', result.events)
        self.diagnostics.cycle(time.perf_counter() - start, result.events)


def main(args: list[str] | None = None) -> int:
    """Run the tracker adapter until Ctrl-C."""
    return run_node(TrackerAdapter, args)


if __name__ == '__main__':
    raise SystemExit(main())
