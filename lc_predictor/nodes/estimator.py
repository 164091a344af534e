"""
estimator: neighbourhoods -> per-vehicle IDM and MOBIL driving characteristics.

Subscribes ``neighbourhoods`` and, for every frame, runs one cycle of the batched estimator for
all targets at once (GA with eTS-guided bounds over each vehicle's last 3 s, then MOBIL
incentives), publishing ``driving_characteristics`` (reliable) with the input's stamp. State of
a vehicle unseen for ``forget_after_s`` is dropped, so memory stays bounded. Time going back (a
bag that loops) or jumping forward by more than ``reset_after_gap_s`` restarts all state; a
second input within the same 0.1 s frame replaces that frame's step (tracker jitter).
"""

from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from lc_predictor.estimation.characteristics import CharacteristicsTracker
from lc_predictor.estimation.estimator import EstimatorConfig
from lc_predictor.nodes.common import (cycle_diagnostics, float_param, int_param, RELIABLE_QOS,
                                       run_node)
from lc_predictor.nodes.conversions import (characteristics_to_msg, frame_index,
                                            neighbourhoods_from_msg)
from lc_predictor_msgs.msg import DrivingCharacteristicsArray, NeighbourhoodArray
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions


class Estimator(Node):
    """Estimate the driving characteristics of every target, one cycle per frame."""

    def __init__(self, **kwargs) -> None:
        """Declare and validate the parameters, then create the tracker and the topics."""
        super().__init__('estimator', **kwargs)
        defaults = EstimatorConfig()
        config = EstimatorConfig(
            window_steps=int_param(self, 'window_steps', defaults.window_steps, 5, 100,
                                   'steps of history per estimate (0.1 s each)'),
            population=int_param(self, 'population', defaults.population, 4, 500,
                                 'GA population per vehicle'),
            generations=int_param(self, 'generations', defaults.generations, 0, 100,
                                  'GA generations per cycle (warm-started)'),
            seed=int_param(self, 'seed', 0, 0, 2**31 - 1, 'random seed of the GA'),
            use_clustering=bool(self.declare_parameter(
                'use_clustering', True,
                ParameterDescriptor(description='eTS-guided GA bounds (the paper)')).value))
        config.validate()
        self._politeness = float_param(self, 'politeness', 0.35, 0.0, 1.0, 'MOBIL politeness p')
        self._b_safe = float_param(self, 'b_safe_mps2', 4.0, 0.5, 9.0,
                                   'MOBIL safe deceleration of the new follower (m/s^2)')
        self._forget_after_s = float_param(self, 'forget_after_s', 1.0, 0.1, 600.0,
                                           'drop a vehicle unseen for this long (s)')
        self._reset_after_gap_s = float_param(self, 'reset_after_gap_s', 10.0, 0.5, 3600.0,
                                              'restart all state after a jump in time (s)')
        self._config = config
        self._tracker = self._new_tracker()
        self._last_frame: int | None = None
        self._cycle_ms: list[float] = []
        self._cycles = 0
        self._resets = 0
        overrides = QoSOverridingOptions.with_default_policies()
        self._publisher = self.create_publisher(DrivingCharacteristicsArray,
                                                'driving_characteristics', RELIABLE_QOS,
                                                qos_overriding_options=overrides)
        self.create_subscription(NeighbourhoodArray, 'neighbourhoods',
                                 self.neighbourhoods_callback, RELIABLE_QOS,
                                 qos_overriding_options=overrides)
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self.diagnostics_callback)

    def _new_tracker(self) -> CharacteristicsTracker:
        return CharacteristicsTracker(self._config, politeness=self._politeness,
                                      b_safe=self._b_safe, stale_after_s=self._forget_after_s)

    def neighbourhoods_callback(self, msg: NeighbourhoodArray) -> None:
        """Run one estimation cycle for the frame and publish its characteristics."""
        start = time.perf_counter()
        nbh = neighbourhoods_from_msg(msg)
        frame = frame_index(msg.header)
        gap_frames = int(round(self._reset_after_gap_s / 0.1))
        if self._last_frame is not None and (
                frame < self._last_frame or frame - self._last_frame > gap_frames):
            self.get_logger().warning(
                f'time jumped from frame {self._last_frame} to {frame}: estimator state reset',
                throttle_duration_sec=5.0)
            self._tracker = self._new_tracker()
            self._resets += 1
        self._last_frame = frame
        _, first = np.unique(nbh.target_id, return_index=True)
        if first.size != len(nbh):
            self.get_logger().warning(
                f'{len(nbh) - first.size} duplicate target id(s) in one message dropped',
                throttle_duration_sec=5.0)
            nbh = nbh.select(np.sort(first))
        result = self._tracker.step(nbh)
        values = {
            'time_headway': result.time_headway, 'max_acceleration': result.max_acceleration,
            'acceleration_exponent': result.exponent, 'fitting_error': result.fitting_error,
            'window_length': result.window_length, 'idm_valid': result.idm_valid,
            'incentive_left': result.incentive_left, 'incentive_right': result.incentive_right,
            'left_lane_exists': result.left_valid, 'right_lane_exists': result.right_valid,
            'safe_left': result.safe_left, 'safe_right': result.safe_right,
            'cluster_index': result.cluster_index, 'cluster_count': result.cluster_count}
        self._publisher.publish(characteristics_to_msg(nbh.target_id, values, msg.header))
        self._cycles += 1
        self._cycle_ms.append((time.perf_counter() - start) * 1e3)
        del self._cycle_ms[:-200]

    def diagnostics_callback(self) -> None:
        """Publish the cycle time, vehicle count and resets."""
        self._diagnostics.publish(cycle_diagnostics(
            self, 'estimator', self._cycle_ms,
            'estimating' if self._cycles else 'waiting for input',
            {'cycles': self._cycles, 'vehicles_tracked': len(self._tracker),
             'resets': self._resets}))


def main(args: list[str] | None = None) -> int:
    """Run the estimator until Ctrl-C."""
    return run_node(Estimator, args)


if __name__ == '__main__':
    raise SystemExit(main())
