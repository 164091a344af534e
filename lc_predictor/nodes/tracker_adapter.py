"""
tracker_adapter: tracked objects -> seven-vehicle neighbourhoods, every frame.

Subscribes ``tracked_objects`` (TrackedObjectArray, best-effort sensor QoS), validates the objects,
derives unknown lanes from d and the lane geometry, and publishes the neighbourhood of every
selected target on ``neighbourhoods`` (NeighbourhoodArray, reliable) with the input's stamp.
The host vehicle counts as traffic for its neighbours but is never a target itself.
"""

from __future__ import annotations

from lc_predictor.nodes.common import (choice_param, float_param, int_param, RELIABLE_QOS,
                                       run_node, SENSOR_QOS)
from lc_predictor.nodes.conversions import neighbourhoods_to_msg, objects_from_msg, stamp_seconds
from lc_predictor.traffic.neighbourhood import build_neighbourhoods
from lc_predictor.traffic.tracked_objects import LaneGeometry, sanitize_objects, to_trajectories
from lc_predictor_msgs.msg import NeighbourhoodArray, TrackedObjectArray
import numpy as np
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions


class TrackerAdapter(Node):
    """Turn each tracker message into the neighbourhoods of its targets."""

    def __init__(self, **kwargs) -> None:
        super().__init__('tracker_adapter', **kwargs)
        self._geometry = LaneGeometry(
            lane_count=int_param(self, 'lane_count', 6, 1, 20, 'mainline lanes, 1 = leftmost'),
            lane_width_m=float_param(self, 'lane_width_m', 3.66, 1.5, 6.0,
                                     'lane width used to derive lanes from d (m)'),
            ramp_lanes=int_param(self, 'ramp_lanes', 1, 0, 2,
                                 'extra lanes right of the mainline (on-ramp)'))
        self._selection = choice_param(self, 'target_selection', 'all', ('all', 'host_range'),
                                       'which vehicles get a neighbourhood')
        self._range_m = float_param(self, 'target_range_m', 150.0, 1.0, 2000.0,
                                    'with host_range: targets within this distance of the host')
        overrides = QoSOverridingOptions.with_default_policies()
        self._publisher = self.create_publisher(NeighbourhoodArray, 'neighbourhoods',
                                                RELIABLE_QOS, qos_overriding_options=overrides)
        self._subscription = self.create_subscription(
            TrackedObjectArray, 'tracked_objects', self.objects_callback, SENSOR_QOS,
            qos_overriding_options=overrides)
        self.get_logger().info(
            f'lanes={self._geometry.lane_count}+{self._geometry.ramp_lanes} '
            f'width={self._geometry.lane_width_m} m, targets={self._selection}')

    def objects_callback(self, msg: TrackedObjectArray) -> None:
        """Validate the objects, build neighbourhoods and publish them."""
        try:
            frame, report = sanitize_objects(objects_from_msg(msg), self._geometry)
        except ValueError as err:
            self.get_logger().warning(f'tracker message dropped: {err}',
                                      throttle_duration_sec=5.0)
            return
        if report.total_dropped:
            self.get_logger().warning(report.describe(), throttle_duration_sec=5.0)
        traj = to_trajectories(frame, stamp_seconds(msg.header))
        targets = frame.ids[~frame.is_host]
        if self._selection == 'host_range':
            host = np.flatnonzero(frame.is_host)
            if host.size == 0:
                self.get_logger().warning('target_selection=host_range but no host object',
                                          throttle_duration_sec=5.0)
                targets = targets[:0]
            else:
                near = np.abs(frame.s - frame.s[host[0]]) <= self._range_m
                targets = frame.ids[near & ~frame.is_host]
        nbh = build_neighbourhoods(traj, self._geometry.lane_count,
                                   lane_width_m=self._geometry.lane_width_m, target_ids=targets)
        self._publisher.publish(neighbourhoods_to_msg(nbh, msg.header))


def main(args: list[str] | None = None) -> int:
    """Run the tracker adapter until Ctrl-C."""
    return run_node(TrackerAdapter, args)


if __name__ == '__main__':
    raise SystemExit(main())
