"""Lane maps, map-frame objects and their projection onto the road; input resampling (no ROS)."""

from lc_predictor.road.lane_map import LaneMap, LaneMapError, LanePiece, load_lane_map, MapLane
from lc_predictor.road.map_objects import (ConversionReport, from_road_frame, MapObjects,
                                           to_object_frame)
from lc_predictor.road.projection import Polyline, RoadProjection, RoadState

__all__ = ['ConversionReport', 'from_road_frame', 'LaneMap', 'LaneMapError', 'LanePiece',
           'load_lane_map', 'MapLane', 'MapObjects', 'Polyline', 'RoadProjection', 'RoadState',
           'to_object_frame']
