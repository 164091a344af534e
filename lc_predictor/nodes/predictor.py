"""
predictor: neighbourhoods + driving characteristics -> P(LCL), P(LCR), P(LK) per target.

Pairs ``neighbourhoods`` and ``driving_characteristics`` by header stamp, appends one feature row
per target to its history and runs the LSTM on the last 30 rows of all targets in one batch.
Publishes ``lane_change_predictions`` (reliable), ``lane_change_markers`` (MarkerArray for RViz
and Foxglove) and ``/diagnostics`` once a second with the cycle time.

When the model uses characteristics and none arrive for a stamp (the estimator is not running
or is late), that frame is not predicted unless ``predict_without_characteristics`` is true; then
predictions are published with ``characteristics_valid = false``.
"""

from __future__ import annotations

from collections import OrderedDict
from pathlib import Path
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from lc_predictor.model.checkpoint import ModelError
from lc_predictor.model.features import CHARACTERISTICS, row_features
from lc_predictor.model.inference import Predictor
from lc_predictor.model.online import FeatureHistory
from lc_predictor.nodes.common import (cycle_diagnostics, float_param, int_param, RELIABLE_QOS,
                                       run_node, stamp_to_ns)
from lc_predictor.nodes.conversions import (align_characteristics, characteristics_from_msg,
                                            frame_index, neighbourhoods_from_msg,
                                            predictions_to_msg)
from lc_predictor_msgs.msg import (DrivingCharacteristicsArray, LaneChangePredictionArray,
                                   NeighbourhoodArray)
import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rclpy.qos_overriding_options import QoSOverridingOptions
import torch
from visualization_msgs.msg import Marker, MarkerArray

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / 'models' / 'lane_change_lstm.pt'
_LOOP_BACK_NS = 5_000_000_000  # a stamp this far behind the last frame means time restarted
_COLOURS = ((0.1, 0.4, 1.0), (1.0, 0.2, 0.1), (0.2, 0.8, 0.2))  # LCL blue, LCR red, LK green


class LaneChangePredictorNode(Node):
    """Run the lane-change LSTM for all targets of each frame."""

    def __init__(self, **kwargs) -> None:
        super().__init__('predictor', **kwargs)
        descriptor = ParameterDescriptor(
            description='checkpoint (.pt); empty: the model shipped with the package')
        model_path = str(self.declare_parameter('model_path', '', descriptor).value)
        self._min_history = int_param(self, 'min_history_steps', 10, 1, 30,
                                      'steps of history before a target is predicted')
        self._forget_after_s = float_param(self, 'forget_after_s', 2.0, 0.1, 600.0,
                                           'drop a vehicle unseen for this long (s)')
        self._max_pending = int_param(self, 'max_pending_frames', 20, 1, 1000,
                                      'frames waiting for their characteristics')
        self._without = bool(self.declare_parameter(
            'predict_without_characteristics', False,
            ParameterDescriptor(description='predict frames whose characteristics never came '
                                            '(flagged characteristics_valid=false)')).value)
        # torch's default of one intra-op thread per core spin-waits when the machine is busy:
        # measured 436 ms against 6.5 ms for 100 windows on 2 loaded cores. One thread is best.
        torch.set_num_threads(int_param(self, 'torch_threads', 1, 1, 64,
                                        'intra-op threads of the LSTM inference'))
        path = Path(model_path) if model_path else DEFAULT_MODEL
        try:
            self._predictor = Predictor.from_checkpoint(path)
        except (ModelError, OSError) as err:
            raise ValueError(f'cannot load model_path {path}: {err}') from err
        names = self._predictor.feature_names
        self._needs_characteristics = any(n in CHARACTERISTICS for n in names)
        self._history = FeatureHistory(len(names), self._predictor.steps, max_gap_frames=2)
        self._pending: OrderedDict[int, list] = OrderedDict()
        self._last_done_ns = -1
        self._cycle_ms: list[float] = []
        self._published = 0
        self._skipped = 0

        overrides = QoSOverridingOptions.with_default_policies()
        self._publisher = self.create_publisher(LaneChangePredictionArray,
                                                'lane_change_predictions', RELIABLE_QOS,
                                                qos_overriding_options=overrides)
        self._markers = self.create_publisher(MarkerArray, 'lane_change_markers', RELIABLE_QOS)
        self._diagnostics = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_subscription(NeighbourhoodArray, 'neighbourhoods',
                                 self.neighbourhoods_callback, RELIABLE_QOS,
                                 qos_overriding_options=overrides)
        self.create_subscription(DrivingCharacteristicsArray, 'driving_characteristics',
                                 self.characteristics_callback, RELIABLE_QOS,
                                 qos_overriding_options=overrides)
        self.create_timer(1.0, self.diagnostics_callback)
        self.get_logger().info(f'model {path.name}: layout {self._predictor.loaded.layout}, '
                               f'{len(names)} features, {self._predictor.steps} steps')

    def neighbourhoods_callback(self, msg: NeighbourhoodArray) -> None:
        """Store the frame; predict it now if it needs no characteristics."""
        self._receive(stamp_to_ns(msg.header.stamp), 0, msg)

    def characteristics_callback(self, msg: DrivingCharacteristicsArray) -> None:
        """Store the characteristics of a frame and predict the frame if complete."""
        self._receive(stamp_to_ns(msg.header.stamp), 1, msg)

    def _receive(self, ns: int, kind: int, msg: object) -> None:
        if self._last_done_ns - _LOOP_BACK_NS < ns <= self._last_done_ns:
            return  # a late copy of a frame already predicted
        if ns <= self._last_done_ns - _LOOP_BACK_NS:
            self._pending.clear()  # time went far back (a bag that loops): start over
            self._last_done_ns = -1
        entry = self._pending.setdefault(ns, [None, None])
        entry[kind] = msg
        while len(self._pending) > self._max_pending:
            old_ns, (nbh, _) = self._pending.popitem(last=False)
            if nbh is not None and self._without:
                self._predict(old_ns, nbh, None)
            elif nbh is not None:
                self._skipped += 1
                self.get_logger().warning(
                    'no driving characteristics for a frame: not predicted (is the estimator '
                    'running?)', throttle_duration_sec=5.0)
        nbh, chars = entry
        if nbh is not None and (chars is not None or not self._needs_characteristics):
            del self._pending[ns]
            self._predict(ns, nbh, chars)

    def _predict(self, ns: int, nbh_msg: NeighbourhoodArray,
                 chars_msg: DrivingCharacteristicsArray | None) -> None:
        start = time.perf_counter()
        nbh = neighbourhoods_from_msg(nbh_msg)
        if chars_msg is not None:
            char_ids, values = characteristics_from_msg(chars_msg)
        else:
            char_ids, values = np.zeros(0, dtype=np.int64), {}
        chars = align_characteristics(nbh.target_id, char_ids, values)
        if chars_msg is None:
            chars = None
        frame = frame_index(nbh_msg.header)
        rows = row_features(nbh, chars, self._predictor.feature_names)
        self._history.push(frame, nbh.target_id, rows)
        self._history.drop_stale(frame, int(round(self._forget_after_s / 0.1)))
        ids = nbh.target_id
        windows, length = self._history.windows(ids)
        ready = length >= self._min_history
        probabilities = self._predictor.predict(windows[ready], length[ready])
        valid = np.zeros(len(ids), dtype=bool) if chars is None else chars['found']
        out = predictions_to_msg(ids[ready].tolist(), probabilities, length[ready], valid[ready],
                                 nbh_msg.header)
        self._publisher.publish(out)
        self._markers.publish(self._marker_array(nbh_msg, nbh, ready, probabilities))
        self._last_done_ns = ns
        self._published += 1
        self._cycle_ms.append((time.perf_counter() - start) * 1e3)
        del self._cycle_ms[:-200]

    def _marker_array(self, header_msg: NeighbourhoodArray, nbh, ready: np.ndarray,
                      probabilities: np.ndarray) -> MarkerArray:
        """Return one arrow per predicted target: colour = manoeuvre, length = confidence."""
        markers = MarkerArray()
        clear = Marker(header=header_msg.header, action=Marker.DELETEALL)
        markers.markers.append(clear)
        # a corrupt input position must not put NaN or inf into the published markers
        s = np.nan_to_num(nbh.s[ready, 0], nan=0.0, posinf=0.0, neginf=0.0).tolist()
        lateral = np.nan_to_num((nbh.lane[ready, 0] - 0.5) * 3.66 + nbh.lateral_offset[ready, 0],
                                nan=0.0, posinf=0.0, neginf=0.0)
        for k, (vid, p) in enumerate(zip(nbh.target_id[ready].tolist(), probabilities)):
            maneuver = int(np.argmax(p))
            marker = Marker(header=header_msg.header, ns='lane_change', id=int(vid) % 2**31,
                            type=Marker.ARROW, action=Marker.ADD)
            marker.pose.position.x = float(s[k])
            marker.pose.position.y = -float(lateral[k])  # ROS y points left, d points right
            yaw = {0: np.pi / 2, 1: -np.pi / 2, 2: 0.0}[maneuver]
            marker.pose.orientation.z = float(np.sin(yaw / 2))
            marker.pose.orientation.w = float(np.cos(yaw / 2))
            marker.scale.x = 1.0 + 4.0 * float(p[maneuver])
            marker.scale.y = marker.scale.z = 0.6
            marker.color.r, marker.color.g, marker.color.b = _COLOURS[maneuver]
            marker.color.a = 0.9
            marker.lifetime.nanosec = 300_000_000
            markers.markers.append(marker)
        return markers

    def diagnostics_callback(self) -> None:
        """Publish the cycle time and counters; WARN when frames went unpredicted."""
        message = 'predicting' if self._cycle_ms else 'waiting for input'
        level = DiagnosticStatus.OK
        if self._skipped:
            message = f'{self._skipped} frame(s) without characteristics not predicted'
            level = DiagnosticStatus.WARN
        self._diagnostics.publish(cycle_diagnostics(
            self, 'predictor', self._cycle_ms, message,
            {'frames_predicted': self._published, 'frames_skipped': self._skipped,
             'vehicles_tracked': len(self._history)}, level))


def main(args: list[str] | None = None) -> int:
    """Run the predictor until Ctrl-C."""
    return run_node(LaneChangePredictorNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
