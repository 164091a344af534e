"""
cut_in_monitor: an example planner-side node that watches for cut-ins into the host's lane.

Subscribes ``lane_change_predictions`` (reliable, volatile, as the predictor publishes them) and
the tracker's ``tracked_objects`` (to know where the host is: the object flagged ``is_host``, or
the one with id ``host_id``). A *cut-in* is a vehicle in a lane next to the host's, whose front is
ahead of the host's front and whose rear is at most ``max_gap_m`` ahead of it, with
P(lane change towards the host's lane) above ``min_probability``: LCR for the lane to the
left, LCL for the lane to the right. Each predictions message is matched with the tracker
message nearest its stamp, within ``STAMP_TOLERANCE_S`` (the predictions' stamp is the input's,
or its 0.1 s grid time when the node resamples its input), once the tracker stream has reached
that stamp: the predictions of a frame can arrive before this node's copy of the frame itself
(they come from a fast node, the frame over another connection), so they wait for it, at most
``WAITING_PREDICTIONS`` messages. Publishes

- ``cut_in_warning`` (``std_msgs/Bool``): whether any vehicle is cutting in, every frame;
- ``cut_ins`` (``lc_predictor_msgs/LaneChangePredictionArray``): the predictions of those
  vehicles, same header, for a planner that wants the expected time and the target lane;

and logs a throttled warning naming the vehicle, its gap, probability and expected time.

Run: ``ros2 run lc_predictor cut_in_monitor --ros-args -p host_id:=42`` (see the README) or
``python examples/cut_in_monitor.py``.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
from operator import attrgetter
import sys

from lc_predictor.nodes.common import float_param, int_param, run_node
from lc_predictor.nodes.conversions import objects_from_msg, stamp_seconds
from lc_predictor.traffic.tracked_objects import LaneGeometry
from lc_predictor.traffic.trajectories import LANE_WIDTH_M
from lc_predictor_msgs.msg import LaneChangePredictionArray, TrackedObjectArray
import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool

# what the predictor publishes: reliable, volatile, newest frame (a planner wants no stale one)
PREDICTIONS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                             reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
# tracker input, as sensor data: best effort matches any publisher; a few frames kept so that
# the frame a prediction is for is still at hand when it arrives
TRACKER_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE)
KEPT_FRAMES = 50  # tracker frames kept for matching by stamp (5 s at 10 Hz)
STAMP_TOLERANCE_S = 0.1  # furthest a tracker frame's stamp may be from the predictions' one
STAMP_EPSILON_S = 1e-6  # stamps this close are the same time (float seconds from sec, nanosec)
WAITING_PREDICTIONS = 20  # predictions messages kept while their tracker frame is not here yet
RESTART_BACK_S = 1.0  # a tracker stamp this far before the newest one starts the stream over


@dataclass(frozen=True)
class HostView:
    """One tracker frame as the monitor needs it: the host and every object's extent."""

    host_s: float  # host front bumper along the road (m)
    host_lane: int  # host lane index (1 = leftmost)
    ids: np.ndarray  # (N,) object ids, sorted
    s: np.ndarray  # (N,) front bumpers (m)
    length: np.ndarray  # (N,) lengths (m)


@dataclass(frozen=True)
class CutIns:
    """The vehicles cutting in at one frame (index into the predictions and their figures)."""

    index: np.ndarray  # (K,) rows of the predictions message
    vehicle_id: np.ndarray  # (K,)
    gap_m: np.ndarray  # (K,) rear bumper of the vehicle minus host front bumper (m)
    probability: np.ndarray  # (K,) P(change towards the host lane)
    from_left: np.ndarray  # (K,) bool: the vehicle is in the lane left of the host


def host_view(ids: np.ndarray, is_host: np.ndarray, s: np.ndarray, d: np.ndarray,
              lane: np.ndarray, length: np.ndarray, host_id: int,
              geometry: LaneGeometry) -> HostView | None:
    """
    Return a tracker frame's host and object extents, or None without a usable host.

    :param host_id: the host's id, or -1 for the object flagged ``is_host``.
    :param geometry: lane width to derive a lane from ``d`` where the tracker gives none (0).
    """
    ids = np.asarray(ids, dtype=np.int64)
    host = np.flatnonzero(ids == host_id) if host_id >= 0 else \
        np.flatnonzero(np.asarray(is_host, dtype=bool))
    if host.size == 0:
        return None
    h = int(host[0])
    host_lane = int(lane[h]) if int(lane[h]) > 0 else int(geometry.lane_of(np.array([d[h]]))[0])
    if host_lane < 1 or not np.isfinite(s[h]):
        return None
    order = np.argsort(ids, kind='stable')
    return HostView(float(s[h]), host_lane, ids[order], np.asarray(s, dtype=np.float64)[order],
                    np.asarray(length, dtype=np.float64)[order])


def find_cut_ins(view: HostView, vehicle_id: np.ndarray, current_lane: np.ndarray,
                 p_left: np.ndarray, p_right: np.ndarray, max_gap_m: float,
                 min_probability: float) -> CutIns:
    """
    Return the predicted vehicles that cut into the host's lane ahead of it.

    :param view: the host and object extents of the predictions' frame.
    :param vehicle_id: (M,) predicted vehicles.
    :param current_lane: (M,) their lanes (1 = leftmost).
    :param p_left: (M,) their P(LCL).
    :param p_right: (M,) their P(LCR).
    :param max_gap_m: furthest rear bumper ahead of the host's front (m).
    :param min_probability: P(change towards the host lane) above which a vehicle cuts in.
    """
    vehicle_id = np.asarray(vehicle_id, dtype=np.int64)
    lane = np.asarray(current_lane, dtype=np.int64)
    pos = np.minimum(np.searchsorted(view.ids, vehicle_id), len(view.ids) - 1)  # host included
    seen = view.ids[pos] == vehicle_id
    front = view.s[pos]
    gap = front - view.length[pos] - view.host_s
    from_left = lane == view.host_lane - 1
    towards = np.where(from_left, np.asarray(p_right, dtype=np.float64),
                       np.where(lane == view.host_lane + 1,
                                np.asarray(p_left, dtype=np.float64), 0.0))
    hit = np.flatnonzero(seen & (front > view.host_s) & (gap <= max_gap_m)
                         & (towards > min_probability))
    return CutIns(hit, vehicle_id[hit], gap[hit], towards[hit], from_left[hit])


_PREDICTION_COLUMNS = attrgetter('vehicle_id', 'current_lane', 'probability_lane_change_left',
                                 'probability_lane_change_right')


class RecentFrames:
    """The last tracker frames (host views), found again by the stamp nearest a prediction's."""

    def __init__(self, size: int = KEPT_FRAMES) -> None:
        """Keep at most ``size`` frames, the oldest forgotten first."""
        self._stamps: deque[float] = deque(maxlen=size)
        self._views: deque[HostView | None] = deque(maxlen=size)
        self._newest = -math.inf  # newest stamp since the stream (re)started

    def add(self, stamp_s: float, view: HostView | None) -> bool:
        """
        Store a frame's view (None: the frame had no host); return whether the stream restarted.

        A stamp more than ``RESTART_BACK_S`` before the newest one (a bag played again) starts
        over: the frames of the earlier pass are forgotten, so that they neither match nor count
        as reached; a frame a little late (out of order) is only added.
        """
        restarted = self._newest - stamp_s > RESTART_BACK_S
        if restarted:
            self._stamps.clear()
            self._views.clear()
            self._newest = -math.inf
        self._stamps.append(stamp_s)
        self._views.append(view)
        self._newest = max(self._newest, stamp_s)
        return restarted

    def reached(self, stamp_s: float) -> bool:
        """Return whether a frame at or after the stamp has come (no nearer one can follow)."""
        return self._newest >= stamp_s - STAMP_EPSILON_S

    def nearest(self, stamp_s: float, tolerance_s: float = STAMP_TOLERANCE_S
                ) -> tuple[bool, HostView | None]:
        """Return whether a frame lies within ``tolerance_s`` of the stamp, and its view."""
        if not self._stamps:
            return False, None
        offset = np.abs(np.asarray(self._stamps) - stamp_s)
        k = int(np.argmin(offset))
        if offset[k] > tolerance_s + STAMP_EPSILON_S:
            return False, None
        return True, self._views[k]


class CutInMonitor(Node):
    """Warn about vehicles predicted to cut into the host's lane."""

    def __init__(self) -> None:
        """Declare the parameters and create the subscriptions and publishers."""
        super().__init__('cut_in_monitor')
        self.host_id = int_param(self, 'host_id', -1, -1, 2**32 - 1,
                                 'id of the host object; -1: the object flagged is_host')
        self.max_gap_m = float_param(self, 'max_gap_m', 40.0, 1.0, 500.0,
                                     "furthest a cut-in's rear bumper is ahead of the host's "
                                     'front (m)')
        self.min_probability = float_param(self, 'min_probability', 0.5, 0.0, 0.99,
                                           'P(change towards the host lane) above which a '
                                           'vehicle cuts in')
        self.geometry = LaneGeometry(lane_width_m=float_param(
            self, 'lane_width_m', LANE_WIDTH_M, 1.5, 6.0,
            'lane width, for a host lane the tracker does not give (m)'))
        self.frames = RecentFrames()
        self.waiting: deque[LaneChangePredictionArray] = deque()
        self.create_subscription(TrackedObjectArray, 'tracked_objects', self.on_objects,
                                 TRACKER_QOS)
        self.create_subscription(LaneChangePredictionArray, 'lane_change_predictions',
                                 self.on_predictions, PREDICTIONS_QOS)
        self.warning = self.create_publisher(Bool, 'cut_in_warning', PREDICTIONS_QOS)
        self.cut_ins = self.create_publisher(LaneChangePredictionArray, 'cut_ins',
                                             PREDICTIONS_QOS)

    def on_objects(self, msg: TrackedObjectArray) -> None:
        """Keep the host and object extents of a tracker frame, by stamp."""
        try:
            o = objects_from_msg(msg)
            view = host_view(o.ids, o.is_host, o.s, o.d, o.lane, o.length, self.host_id,
                             self.geometry)
        except ValueError as err:
            self.get_logger().warning(f'tracker message ignored: {err}',
                                      throttle_duration_sec=5.0)
            return
        if self.frames.add(stamp_seconds(msg.header), view):
            self.waiting.clear()  # predictions of the earlier pass: their frames are gone
        self.match_waiting()

    def on_predictions(self, msg: LaneChangePredictionArray) -> None:
        """Queue a frame's predictions until its tracker frame is here, then answer them."""
        if len(self.waiting) >= WAITING_PREDICTIONS:
            self.waiting.popleft()
            self.get_logger().warning('predictions waited too long for their tracker frame; '
                                      'skipped', throttle_duration_sec=5.0)
        self.waiting.append(msg)
        self.match_waiting()

    def match_waiting(self) -> None:
        """Answer the waiting predictions, oldest first, whose tracker frame has come."""
        while self.waiting:
            stamp_s = stamp_seconds(self.waiting[0].header)
            if not self.frames.reached(stamp_s):
                return
            self.answer(self.waiting.popleft(), stamp_s)

    def answer(self, msg: LaneChangePredictionArray, stamp_s: float) -> None:
        """Find the cut-ins of one frame (its stamp in s), publish them and warn."""
        found, view = self.frames.nearest(stamp_s)
        if not found:
            self.get_logger().warning('predictions for a stamp with no tracker frame here; '
                                      'skipped', throttle_duration_sec=5.0)
            return
        if view is None:
            self.get_logger().warning('no host in the tracker frame (is_host or host_id); '
                                      'skipped', throttle_duration_sec=5.0)
            return
        columns = list(zip(*map(_PREDICTION_COLUMNS, msg.predictions))) or [()] * 4
        found = find_cut_ins(view, *(np.asarray(c) for c in columns), self.max_gap_m,
                             self.min_probability)
        self.cut_ins.publish(LaneChangePredictionArray(
            header=msg.header, predictions=[msg.predictions[i] for i in found.index.tolist()]))
        self.warning.publish(Bool(data=bool(found.index.size)))
        if found.index.size:
            k = int(np.argmin(found.gap_m))  # the nearest one
            p = msg.predictions[int(found.index[k])]
            when = (f'in {p.time_to_lane_change:.1f} s (sd {p.time_to_lane_change_std:.1f} s)'
                    if p.has_time_to_lane_change else 'time unknown (model without TTLC head)')
            side = 'left' if found.from_left[k] else 'right'
            self.get_logger().warning(
                f'cut-in: vehicle {p.vehicle_id} from the {side} lane into lane '
                f'{view.host_lane}, {found.gap_m[k]:.1f} m ahead, '
                f'P={found.probability[k]:.2f}, {when}'
                + (f' (+{found.index.size - 1} more)' if found.index.size > 1 else ''),
                throttle_duration_sec=1.0)


def main(args: list[str] | None = None) -> int:
    """Run the monitor until Ctrl-C (the package's node runner: clean exit on SIGINT/SIGTERM)."""
    return run_node(CutInMonitor, args)


if __name__ == '__main__':
    sys.exit(main())
