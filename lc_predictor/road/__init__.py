"""Lane maps, map-frame objects and their projection onto the road; input resampling (no ROS)."""

from lc_predictor.road.lane_map import LaneMap, LaneMapError, LanePiece, load_lane_map, MapLane
from lc_predictor.road.map_objects import (ConversionReport, from_road_frame, MapInput,
                                           MapObjects, to_object_frame)
from lc_predictor.road.projection import Polyline, RoadProjection, RoadState
from lc_predictor.road.resampling import GridResampler, ResamplerConfig, ResampleReport

__all__ = ['ConversionReport', 'from_road_frame', 'GridResampler', 'LaneMap', 'LaneMapError',
           'LanePiece', 'load_lane_map', 'MapInput', 'MapLane', 'MapObjects', 'Polyline',
           'ResamplerConfig', 'ResampleReport', 'RoadProjection', 'RoadState', 'to_object_frame']
