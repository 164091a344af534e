"""Test of the marker geometry: position, direction, length and colour of each target's arrow."""

import math

from lc_predictor.nodes.markers import marker_array
from lc_predictor.stages import PredictorOutput
from lc_predictor.traffic.neighbourhood import Neighbourhoods
import numpy as np
from std_msgs.msg import Header
from visualization_msgs.msg import Marker


def _neighbourhoods(s, lane, offset) -> Neighbourhoods:
    """Return targets alone in their neighbourhoods at s (m), lane and lateral offset (m)."""
    n = len(s)

    def slots(target, fill=0.0, dtype=np.float64):
        out = np.full((n, 7), fill, dtype=dtype)
        out[:, 0] = target
        return out

    return Neighbourhoods(
        frame=np.zeros(n, np.int64), time_s=np.zeros(n), ids=slots(np.arange(n) + 7, -1, np.int64),
        present=slots(True, False, bool), s=slots(s), v=slots(20.0), a=slots(0.0),
        lane=slots(lane, 0, np.int64), length=slots(4.5), lateral_offset=slots(offset),
        vd=slots(0.0), left_lane_exists=np.ones(n, bool), right_lane_exists=np.ones(n, bool))


def test_arrow_per_target_points_to_the_likeliest_manoeuvre_from_its_position():
    # four targets; the second is not ready (too little history) and gets no arrow
    nbh = _neighbourhoods([50.0, 60.0, 80.0, 90.0], [2, 1, 3, 1], [0.3, 0.0, -0.5, 0.0])
    ready = np.array([True, False, True, True])
    p = np.array([[0.7, 0.2, 0.1], [0.1, 0.6, 0.3], [0.1, 0.1, 0.8]])
    out = PredictorOutput(time_s=1.0, frame=10, tag=None, neighbourhoods=nbh, ready=ready,
                          vehicle_ids=np.array([7, 9, 10]), probabilities=p,
                          history_length=np.array([30, 30, 30]),
                          characteristics_valid=np.ones(3, bool))
    markers = marker_array(out, Header(frame_id='road'), lane_width_m=3.5).markers
    assert markers[0].action == Marker.DELETEALL and len(markers) == 4
    left, right, keep = markers[1:]
    assert (left.id, right.id, keep.id) == (7, 9, 10) and left.header.frame_id == 'road'
    # x along the road; y = -d, d = (lane - 1/2) lane widths from the left edge + offset
    assert left.pose.position.x == 50.0 and right.pose.position.x == 80.0
    assert math.isclose(left.pose.position.y, -(1.5 * 3.5 + 0.3))
    assert math.isclose(right.pose.position.y, -(2.5 * 3.5 - 0.5))
    # yaw +90 degrees (ROS +y is left) for LCL, -90 for LCR, 0 for LK; length 1 m + 4 m * p
    q = left.pose.orientation
    assert math.isclose(2 * math.atan2(q.z, q.w), math.pi / 2)
    q = right.pose.orientation
    assert math.isclose(2 * math.atan2(q.z, q.w), -math.pi / 2)
    assert keep.pose.orientation.z == 0.0 and keep.pose.orientation.w == 1.0
    assert math.isclose(left.scale.x, 1.0 + 4.0 * 0.7)
    assert math.isclose(right.scale.x, 1.0 + 4.0 * 0.6)
    assert math.isclose(keep.scale.x, 1.0 + 4.0 * 0.8)
    assert left.color.b > left.color.r and right.color.r > right.color.b
    assert keep.color.g > max(keep.color.r, keep.color.b)
    # with a decided manoeuvre (the alarm decision) the arrows show it, as the predictions do
    out.maneuver = np.array([2, 2, 0])
    decided = marker_array(out, Header(frame_id='road'), lane_width_m=3.5).markers[1:]
    assert [(m.pose.orientation.z, m.pose.orientation.w) for m in decided[:2]] == [(0.0, 1.0)] * 2
    assert math.isclose(decided[0].scale.x, 1.0 + 4.0 * 0.1)
    assert math.isclose(2 * math.atan2(decided[2].pose.orientation.z,
                                       decided[2].pose.orientation.w), math.pi / 2)
