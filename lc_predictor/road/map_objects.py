"""
Map-frame tracker objects (x, y, yaw, velocity vector) and their conversion to an ObjectFrame.

A tracker reports objects in a Cartesian map frame (``lc_predictor_msgs/MapObjectArray``);
:func:`to_object_frame` projects them with a :class:`RoadProjection` into the road-aligned
:class:`ObjectFrame` that the rest of the pipeline takes, so everything downstream is
unchanged. Objects that cannot be placed on the road are dropped and counted, never passed
on with made-up values. :func:`from_road_frame` is the inverse (road coordinates to map-frame
states on the same lane map), used to rebuild map-frame input from road-frame recordings.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from lc_predictor.road.projection import RoadProjection
from lc_predictor.road.resampling import GridResampler, ResamplerConfig
from lc_predictor.traffic.columns import ColumnTable
from lc_predictor.traffic.tracked_objects import ObjectFrame
import numpy as np


@dataclass
class MapObjects(ColumnTable):
    """The objects of one map-frame tracker message as aligned arrays (SI units, map frame)."""

    ids: np.ndarray
    is_host: np.ndarray
    x: np.ndarray  # centre (m)
    y: np.ndarray  # centre (m)
    yaw: np.ndarray  # heading, counter-clockwise from the x axis (rad)
    vx: np.ndarray  # velocity (m/s)
    vy: np.ndarray
    has_acceleration: np.ndarray
    ax: np.ndarray  # acceleration (m/s^2), meaningful where has_acceleration
    ay: np.ndarray
    length: np.ndarray  # m
    width: np.ndarray  # m
    KINDS: ClassVar[dict[str, type]] = {'ids': np.int64, 'is_host': bool,
                                        'has_acceleration': bool}


@dataclass
class ConversionReport:
    """What to_object_frame dropped, by reason."""

    received: int = 0
    kept: int = 0
    dropped: dict[str, int] = field(default_factory=dict)

    def add(self, reason: str, count: int) -> None:
        """Count objects dropped for one reason."""
        if count:
            self.dropped[reason] = self.dropped.get(reason, 0) + int(count)

    def describe(self) -> str:
        """Return a one-line summary of the dropped objects."""
        reasons = ', '.join(f'{k}: {v}' for k, v in sorted(self.dropped.items()))
        return f'dropped {sum(self.dropped.values())} of {self.received} map objects ({reasons})'

    def merge(self, other: ConversionReport) -> None:
        """Add another report's counts to this one."""
        self.received += other.received
        self.kept += other.kept
        for reason, count in other.dropped.items():
            self.add(reason, count)


def to_object_frame(objects: MapObjects, road: RoadProjection, *,
                    min_reverse_speed_mps: float = 1.0) -> tuple[ObjectFrame, ConversionReport]:
    """
    Project map-frame objects onto the road as the road-aligned objects of one frame.

    Dropped (and counted): non-finite position, yaw or velocity; a centre more than the
    road's ``off_road_margin_m`` outside every lane; a velocity against the driving direction
    faster than ``min_reverse_speed_mps`` (oncoming traffic). The lateral speed is the
    tracker's (``has_vd``), the acceleration and the rate of the lateral speed (``ad``, NaN
    elsewhere) are given where ``has_acceleration``; each
    object's ``lane_count`` is the number of lanes present at its position (lanes that begin
    and end), which decides whether a lane exists to its left or right.

    :param objects: the objects of one message
    :param road: the projection of the lane map
    :param min_reverse_speed_mps: slowest speed against the lanes that drops an object (m/s)
    :return: the objects in the road frame and a report of what was dropped
    """
    report = ConversionReport(received=len(objects))
    finite = np.ones(len(objects), dtype=bool)
    for name in ('x', 'y', 'yaw', 'vx', 'vy'):
        finite &= np.isfinite(getattr(objects, name))
    report.add('non-finite pose or velocity', np.count_nonzero(~finite))
    objects = objects.select(finite)
    has_a = objects.has_acceleration & np.isfinite(objects.ax) & np.isfinite(objects.ay)
    length = np.where(np.isfinite(objects.length) & (objects.length > 0), objects.length, 4.5)
    state = road.project_states(
        np.column_stack((objects.x, objects.y)), objects.yaw, length,
        np.column_stack((objects.vx, objects.vy)),
        np.where(has_a[:, None], np.column_stack((objects.ax, objects.ay)), 0.0))
    on_road = state.lane > 0
    report.add('off the road', np.count_nonzero(~on_road))
    oncoming = on_road & (state.v < -min_reverse_speed_mps)
    report.add('against the driving direction', np.count_nonzero(oncoming))
    keep = on_road & ~oncoming
    frame = ObjectFrame(
        ids=objects.ids, is_host=objects.is_host, s=state.s, d=state.d, v=state.v,
        vd=state.vd, has_vd=np.ones(len(objects), bool), a=np.where(has_a, state.a, 0.0),
        has_a=has_a, length=objects.length, width=objects.width, lane=state.lane,
        lane_count=state.lane_count, ad=np.where(has_a, state.ad, np.nan)).select(keep)
    report.kept = len(frame)
    return frame, report


def from_road_frame(road: RoadProjection, frame: ObjectFrame, *,
                    iterations: int = 10) -> MapObjects:
    """
    Return map-frame states whose projection on ``road`` gives the road-frame objects back.

    The yaw is the lane heading turned by ``atan2(lateral, longitudinal)`` speed; the centre is
    found by fixed-point iteration so that the front bumper projects onto ``s``.

    :param road: the projection of the lane map the objects lie on
    :param frame: road-frame objects (s of the front bumper, d, lane, v, vd, a, size)
    :param iterations: fixed-point steps for the front-bumper offset
    :raises ValueError: if an object's lane is not present at its s
    """
    half = 0.5 * frame.length
    s_centre = frame.s - half
    for _ in range(iterations):
        offset, heading, width = road.centre_offset(s_centre, frame.d, frame.lane)
        lateral = frame.vd * width / road.lane_width_m
        yaw = heading + np.arctan2(lateral, np.maximum(frame.v, 0.1))
        centre = road.reference.point_at(s_centre, offset)
        front = centre + half[:, None] * np.column_stack((np.cos(yaw), np.sin(yaw)))
        s_centre = s_centre + frame.s - road.reference.project(front)[0]
    offset, heading, width = road.centre_offset(s_centre, frame.d, frame.lane)
    centre = road.reference.point_at(s_centre, offset)
    tangent = np.column_stack((np.cos(heading), np.sin(heading)))
    normal = np.column_stack((tangent[:, 1], -tangent[:, 0]))
    lateral = frame.vd * width / road.lane_width_m
    velocity = frame.v[:, None] * tangent + lateral[:, None] * normal
    acceleration = frame.a[:, None] * tangent
    yaw = heading + np.arctan2(lateral, np.maximum(frame.v, 0.1))
    return MapObjects(ids=frame.ids, is_host=frame.is_host, x=centre[:, 0], y=centre[:, 1],
                      yaw=yaw, vx=velocity[:, 0], vy=velocity[:, 1], has_acceleration=frame.has_a,
                      ax=acceleration[:, 0], ay=acceleration[:, 1], length=frame.length,
                      width=frame.width)


class MapInput:
    """
    Map-frame tracker messages -> road-frame objects on the 0.1 s grid (what a node calls).

    Each message is projected (:func:`to_object_frame`) and resampled per track
    (:class:`~lc_predictor.road.resampling.GridResampler`); :attr:`conversion` and
    ``resampler.report`` count everything dropped, bridged or flagged since the start.
    """

    def __init__(self, road: RoadProjection, config: ResamplerConfig = ResamplerConfig()
                 ) -> None:
        """Start with no messages."""
        self.road = road
        self.resampler = GridResampler(config)
        self.conversion = ConversionReport()

    def push(self, stamp_s: float, objects: MapObjects) -> list[tuple[float, ObjectFrame]]:
        """
        Take one message; return the grid frames it completes.

        :param stamp_s: the message's measurement time (s)
        :param objects: its objects in the lane map's frame
        :return: (grid time in s, road-frame objects) in time order
        """
        frame, report = to_object_frame(objects, self.road)
        self.conversion.merge(report)
        period = self.resampler.config.period_s
        return [(k * period, grid) for k, grid in self.resampler.push(stamp_s, frame)]
