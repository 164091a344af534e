"""
Markers for RViz and Foxglove: one arrow per predicted target, and when to publish them.

Colour = manoeuvre (blue left, red right, green keep), length = its probability, position = the
target's s and its lateral position from the lane (lane centre plus offset, with the adapter's
lane width). Published only when subscribed, at most ``marker_rate_hz`` by the input stamps.

Marker ids are the vehicle ids, collision-free: RViz tells markers apart by (namespace, id) and
the id is an int32, so track ids 0 .. 2**31 - 1 go to namespace ``lane_change`` and 2**31 ..
2**32 - 1 (the rest of the message's uint32) to ``lane_change_high`` with 2**31 subtracted. Ids
outside uint32 get no marker, as they get no prediction.
"""

from __future__ import annotations

from lc_predictor.nodes.conversions import id_out_of_range
from lc_predictor.stages import PredictorOutput
import numpy as np
from std_msgs.msg import Header
from visualization_msgs.msg import Marker, MarkerArray

_COLOURS = ((0.1, 0.4, 1.0), (1.0, 0.2, 0.1), (0.2, 0.8, 0.2))  # LCL blue, LCR red, LK green
_YAW = (np.pi / 2, -np.pi / 2, 0.0)  # LCL points left (ROS +y), LCR right, LK ahead
_QUATERNION_ZW = tuple((float(np.sin(yaw / 2)), float(np.cos(yaw / 2))) for yaw in _YAW)
LIFETIME_NS = 300_000_000
NAMESPACES = ('lane_change', 'lane_change_high')  # track ids below 2**31, and the others
_INT32_SPAN = 2**31


class MarkerRate:
    """Decide by input stamps whether a frame's markers are due (at most ``rate_hz``)."""

    def __init__(self, rate_hz: float) -> None:
        """Create the limiter; rate 0 means never."""
        self.period_s = 1.0 / rate_hz if rate_hz > 0.0 else None
        self._last: float | None = None

    def due(self, time_s: float) -> bool:
        """Return whether to publish markers for a frame at time_s (time going back restarts)."""
        if self.period_s is None:
            return False
        if self._last is None or time_s < self._last or time_s - self._last >= \
                self.period_s - 1e-9:
            self._last = time_s
            return True
        return False


def marker_array(prediction: PredictorOutput, header: Header, lane_width_m: float
                 ) -> MarkerArray:
    """Return one arrow per predicted target after a DELETEALL (no NaN or inf in any field)."""
    nbh, ready, probabilities = prediction.neighbourhoods, prediction.ready, \
        prediction.probabilities
    markers = MarkerArray()
    markers.markers.append(Marker(header=header, action=Marker.DELETEALL))
    s = np.nan_to_num(nbh.s[ready, 0], nan=0.0, posinf=0.0, neginf=0.0).tolist()
    lateral = np.nan_to_num((nbh.lane[ready, 0] - 0.5) * lane_width_m
                            + nbh.lateral_offset[ready, 0], nan=0.0, posinf=0.0,
                            neginf=0.0).tolist()
    ids = np.asarray(prediction.vehicle_ids).reshape(-1)
    drawn = ~id_out_of_range(ids)
    # per-row values as Python floats and ints in one pass each, not per marker
    p = np.asarray(probabilities, dtype=np.float64).reshape(len(ids), 3)
    maneuvers = prediction.decided  # what the predictions topic says (alarm or argmax)
    lengths = (1.0 + 4.0 * p[np.arange(len(ids)), maneuvers]).tolist()
    high = ids >= _INT32_SPAN
    marker_ids = np.where(high, ids - _INT32_SPAN, ids).tolist()
    for k, (maneuver, is_high) in enumerate(zip(maneuvers.tolist(), high.tolist())):
        if not drawn[k]:
            continue
        marker = Marker(header=header, ns=NAMESPACES[is_high], id=marker_ids[k],
                        type=Marker.ARROW, action=Marker.ADD)
        marker.pose.position.x = s[k]
        marker.pose.position.y = -lateral[k]  # ROS y points left, d points right
        marker.pose.orientation.z, marker.pose.orientation.w = _QUATERNION_ZW[maneuver]
        marker.scale.x = lengths[k]
        marker.scale.y = marker.scale.z = 0.6
        marker.color.r, marker.color.g, marker.color.b = _COLOURS[maneuver]
        marker.color.a = 0.9
        marker.lifetime.nanosec = LIFETIME_NS
        markers.markers.append(marker)
    return markers
